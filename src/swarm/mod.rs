//! The swarm lab: N robots and the quorum server in one process, in virtual
//! time, over a simulated network.
//!
//! Only the network and the clocks are simulated. Each robot is the robot
//! agent's own [`AgentCore`] with the paper's initialization
//! ([`join_target`]); the server is the TCP server's own [`QuorumTable`].
//! Each robot has one stream to the server and one back, in order as TCP
//! is: every message has a latency, a jitter and a loss rate, and a late
//! message holds back the ones behind it; a robot keeps the newest answer
//! it has received (by its time), as the agent does. Each robot's clock may be off by a fixed
//! amount. Deterministic for a seed.

pub mod bridge;
pub mod report;
pub mod scenario;

use std::collections::VecDeque;

use crate::protocol::{ClockReport, MeanMsg, Message};
use crate::quorum::{Action, QuorumTable};
use crate::robot::{join_target, AgentCore, Backoff};
use crate::sync::clock_offset::{
    silence_limit, stale_limit, OffsetEstimator, PingPath, PingSample, BURST_INTERVAL_S, PING_BURST,
};
use crate::sync::{phase_spread, wrap_angle, Integrator, MeanRule, Prediction};

pub use report::{write_series_csv, EventReport, Messages, Report};
pub use scenario::{load_scenario, parse_scenario, ScenarioError};

/// Something that happens to the swarm at a given time.
///
/// In a scenario file: `Fall(robot: "r3", t: 10.0)`, `Outage(from: 20.0, to: 30.0)`,
/// `KappaAt(t: 5.0, kappa: 2.0)`, `Partition(robots: ["r1", "r2"], from: 5.0, to: 8.0)`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Event {
    /// The robot falls: its oscillator is lost (reset to a random phase) and
    /// it rejoins through the paper's initialization.
    Fall {
        /// Robot name.
        robot: String,
        /// Time, s.
        t: f64,
    },
    /// The robot leaves the show.
    Leave {
        /// Robot name.
        robot: String,
        /// Time, s.
        t: f64,
    },
    /// The robot (absent until then) joins through the initialization.
    Join {
        /// Robot name.
        robot: String,
        /// Time, s.
        t: f64,
    },
    /// The server is gone from `from` to `to` and comes back empty.
    Outage {
        /// Start, s.
        from: f64,
        /// End, s.
        to: f64,
    },
    /// The operator sets κ.
    KappaAt {
        /// Time, s.
        t: f64,
        /// New κ.
        kappa: f64,
    },
    /// These robots are cut off from the server from `from` to `to`.
    Partition {
        /// Robot names.
        robots: Vec<String>,
        /// Start, s.
        from: f64,
        /// End, s.
        to: f64,
    },
}

impl Event {
    /// Parses the command-line forms `NAME@T`, `T1..T2`, `T=K` and
    /// `NAMES@T1..T2` (names comma-separated) for the event `kind`.
    pub fn parse(kind: &str, text: &str) -> Result<Self, String> {
        let num = |s: &str, what: &str| -> Result<f64, String> {
            s.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v >= 0.0)
                .ok_or_else(|| format!("--{kind} {text}: {what} `{s}` is not a time in seconds"))
        };
        let range = |s: &str| -> Result<(f64, f64), String> {
            let (a, b) = s
                .split_once("..")
                .ok_or_else(|| format!("--{kind} {text}: expected T1..T2"))?;
            let (a, b) = (num(a, "start")?, num(b, "end")?);
            if b <= a {
                return Err(format!("--{kind} {text}: the end must come after the start"));
            }
            Ok((a, b))
        };
        let at = |s: &str| -> Result<(String, String), String> {
            let (n, t) = s
                .split_once('@')
                .ok_or_else(|| format!("--{kind} {text}: expected NAME@T"))?;
            if n.is_empty() {
                return Err(format!("--{kind} {text}: no robot name"));
            }
            Ok((n.to_string(), t.to_string()))
        };
        match kind {
            "fall" | "leave" | "join" => {
                let (robot, t) = at(text)?;
                let t = num(&t, "time")?;
                Ok(match kind {
                    "fall" => Self::Fall { robot, t },
                    "leave" => Self::Leave { robot, t },
                    _ => Self::Join { robot, t },
                })
            }
            "outage" => {
                let (from, to) = range(text)?;
                Ok(Self::Outage { from, to })
            }
            "kappa-at" => {
                let (t, k) = text
                    .split_once('=')
                    .ok_or_else(|| format!("--kappa-at {text}: expected T=K"))?;
                Ok(Self::KappaAt {
                    t: num(t, "time")?,
                    kappa: num(k, "kappa")?,
                })
            }
            "partition" => {
                let (names, r) = at(text)?;
                let (from, to) = range(&r)?;
                Ok(Self::Partition {
                    robots: names.split(',').map(str::to_string).collect(),
                    from,
                    to,
                })
            }
            other => Err(format!("unknown event kind `{other}`")),
        }
    }

    /// The event's kind as the report names it.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Fall { .. } => "fall",
            Self::Leave { .. } => "leave",
            Self::Join { .. } => "join",
            Self::Outage { .. } => "outage",
            Self::KappaAt { .. } => "kappa",
            Self::Partition { .. } => "partition",
        }
    }

    /// The robot it concerns, if one.
    pub fn robot(&self) -> Option<&str> {
        match self {
            Self::Fall { robot, .. } | Self::Leave { robot, .. } | Self::Join { robot, .. } => Some(robot),
            _ => None,
        }
    }

    fn start(&self) -> f64 {
        match self {
            Self::Fall { t, .. } | Self::Leave { t, .. } | Self::Join { t, .. } | Self::KappaAt { t, .. } => *t,
            Self::Outage { from, .. } | Self::Partition { from, .. } => *from,
        }
    }
}

/// A scenario: the swarm, its network and what happens to it.
///
/// A scenario file (`--scenario`, RON) holds any of these fields by name;
/// the ones it leaves out keep their defaults (see `scenarios/`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SwarmConfig {
    /// Number of robots (named r1, r2, …).
    pub robots: usize,
    /// Oscillator period T, s.
    pub period_s: f64,
    /// Initial κ.
    pub kappa: f64,
    /// Simulated time, s.
    pub duration_s: f64,
    /// Oscillator loop step, s.
    pub step_s: f64,
    /// States sent per second by each robot.
    pub send_rate_hz: f64,
    /// Server broadcasts per second.
    pub rate_hz: f64,
    /// Staleness limit, s (server and robots).
    pub stale_s: f64,
    /// The server leaves out a robot not heard from for this long, s.
    pub silence_s: f64,
    /// One-way latency per message, s.
    pub latency_s: f64,
    /// Jitter: each message's latency is uniform in latency ± jitter (≥ 0), s.
    pub jitter_s: f64,
    /// Probability that a message is lost.
    pub loss: f64,
    /// Each robot's clock is off by a random amount in ± this, s.
    pub clock_offset_s: f64,
    /// Each robot's clock runs fast or slow by a random amount in ± this,
    /// parts per million (a crystal with no NTP to discipline it).
    pub clock_drift_ppm: f64,
    /// Robots measure their clock's offset to the server's with ping/pong
    /// and stamp their states in server time (`sync::clock_offset`), as
    /// the agent does; off, they stamp their own clocks (the paper, which
    /// relies on NTP).
    pub clock_sync: bool,
    /// How pings and pongs travel: on each robot's stream, or as datagrams
    /// beside it.
    pub pings: PingPath,
    /// Each robot's oscillator runs fast or slow by a random fraction in
    /// ± this (0.005 is 0.5 %): a local timer that runs off while NTP keeps
    /// its timestamps right.
    pub clock_rate_error: f64,
    /// Add a music leader (named `music`) at fixed speed.
    pub leader: bool,
    /// How states and means are carried across time.
    pub prediction: Prediction,
    /// How the server makes the mean (outliers left out, or the paper's).
    pub mean_rule: MeanRule,
    /// How oscillators are integrated.
    pub integrator: Integrator,
    /// Run without coupling: every robot starts at the common time 0 at phase
    /// 0 (the "NTP start" the paper replaced) and is never pulled.
    pub uncoupled: bool,
    /// Initial phases are scattered over this many radians (0: all start
    /// together through the initialization).
    pub scatter_rad: f64,
    /// Random seed.
    pub seed: u64,
    /// Converged when the widest gap stays under this, ms…
    pub epsilon_ms: f64,
    /// …for at least this long, s (also for each event's recovery).
    pub hold_s: f64,
    /// What happens.
    pub events: Vec<Event>,
    /// Record the spread every this many seconds (time series and plot).
    pub sample_s: f64,
}

impl Default for SwarmConfig {
    fn default() -> Self {
        Self {
            robots: 8,
            period_s: 2.0,
            kappa: 1.0,
            duration_s: 30.0,
            step_s: 0.01,
            send_rate_hz: 50.0,
            rate_hz: 50.0,
            stale_s: 1.0,
            silence_s: crate::quorum::DEFAULT_SILENCE_S,
            latency_s: 0.0,
            jitter_s: 0.0,
            loss: 0.0,
            clock_offset_s: 0.0,
            clock_drift_ppm: 0.0,
            clock_sync: true,
            pings: PingPath::Stream,
            clock_rate_error: 0.0,
            leader: false,
            prediction: Prediction::Linear,
            mean_rule: MeanRule::default(),
            integrator: Integrator::Stable,
            uncoupled: false,
            scatter_rad: 3.0,
            seed: 1,
            epsilon_ms: 10.0,
            hold_s: crate::analysis::DEFAULT_HOLD_S,
            events: Vec::new(),
            sample_s: 0.01,
        }
    }
}

/// SplitMix64: small, fast, deterministic.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [−a, a].
    pub fn symmetric(&mut self, a: f64) -> f64 {
        (self.unit() * 2.0 - 1.0) * a
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Status {
    /// Not in the show (before a join, after a leave).
    Absent,
    /// Getting up or joining: waiting for an answer, then the paper's 1 s.
    Joining { ready_at: Option<f64> },
    /// Dancing.
    Active,
}

struct SimRobot {
    name: String,
    id: u64,
    core: AgentCore,
    status: Status,
    clock_offset_s: f64,
    /// Its clock's rate error (1e-6 per ppm).
    clock_drift: f64,
    /// Its ping samples and the estimate they give (with `clock_sync`).
    clock_samples: OffsetEstimator,
    pings_sent: usize,
    next_ping: f64,
    /// When it last reported its clock to the server (as the agent does,
    /// once a second, with a ping).
    last_clock_report: f64,
    /// Its stream to the server and the one back (answers and pongs): each
    /// in order, as TCP is, so a queue in arrival order.
    outbox: VecDeque<Delayed<Message>>,
    inbox: VecDeque<Delayed<Message>>,
    answer: Option<MeanMsg>,
    /// When the answer arrived (simulated time).
    answer_at: f64,
    /// The arrival time of the last message on the robot's stream to the
    /// server and from it: nothing overtakes it.
    up_free_at: f64,
    down_free_at: f64,
    next_send: f64,
    /// It has danced already (a join after this is a return).
    joined_before: bool,
    /// With its connection lost, when it next tries to connect; and the
    /// agent's schedule for the tries after.
    reconnect_at: Option<f64>,
    backoff: Backoff,
    /// Its phase as its loop stepped it this step (`None`: not stepped).
    stepped_phase: Option<f64>,
}

impl SimRobot {
    /// Its own clock at true time `t`.
    fn local(&self, t: f64) -> f64 {
        self.clock_offset_s + t * (1.0 + self.clock_drift)
    }

    /// The time it stamps: the server's, as far as it knows it.
    fn clock(&self, t: f64) -> f64 {
        let local = self.local(t);
        self.clock_samples.latest().map_or(local, |e| e.server_time(local))
    }
}

/// A message in flight: when it arrives, and its place in the order of
/// sending over the whole network (which breaks ties between streams).
#[derive(Debug, Clone, Copy)]
struct Delayed<T> {
    at: f64,
    seq: u64,
    msg: T,
}

/// Puts a message sent at `sent_at` on a robot's stream (up or down): lost
/// when `delay` is `None`, else arriving `delay` later but never before the
/// message ahead of it (one TCP stream per robot: in order, so a late
/// message holds back those behind it).
fn post<T>(
    stream: &mut VecDeque<Delayed<T>>,
    free_at: &mut f64,
    sent_at: f64,
    delay: Option<f64>,
    seq: &mut u64,
    messages: &mut Messages,
    msg: T,
) {
    messages.sent += 1;
    match delay {
        Some(d) => {
            *seq += 1;
            *free_at = free_at.max(sent_at + d);
            stream.push_back(Delayed {
                at: *free_at,
                seq: *seq,
                msg,
            });
        }
        None => messages.dropped += 1,
    }
}

/// A datagram beside the stream: lost or late on its own, never held
/// behind the stream's messages (nor they behind it).
fn post_datagram<T>(
    stream: &mut VecDeque<Delayed<T>>,
    sent_at: f64,
    delay: Option<f64>,
    seq: &mut u64,
    messages: &mut Messages,
    msg: T,
) {
    messages.sent += 1;
    match delay {
        Some(d) => {
            *seq += 1;
            let at = sent_at + d;
            let i = stream.partition_point(|m| m.at <= at);
            stream.insert(i, Delayed { at, seq: *seq, msg });
        }
        None => messages.dropped += 1,
    }
}

/// Hands `f` every message on a stream that has arrived by `t`, with its
/// arrival time and sending order (between two steps: a clock read on
/// arrival, as a pong's is, reads that).
fn arrived<T>(stream: &mut VecDeque<Delayed<T>>, t: f64, mut f: impl FnMut(f64, u64, T)) {
    while stream.front().is_some_and(|d| d.at <= t) {
        if let Some(d) = stream.pop_front() {
            f(d.at, d.seq, d.msg);
        }
    }
}

/// One recorded instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeriesPoint {
    /// Simulated time, s.
    pub t: f64,
    /// Active followers.
    pub members: usize,
    /// Their RMS deviation, ms.
    pub rms_ms: f64,
    /// Their widest gap, ms.
    pub max_ms: f64,
    /// Order parameter r.
    pub order: f64,
    /// Followers' circular mean phase, rad.
    pub mean_phase: f64,
    /// The leader's phase, if any.
    pub leader_phase: Option<f64>,
}

/// The hello a robot (or the leader) says as it connects.
fn hello(name: &str, leader: bool) -> Message {
    Message::Hello {
        name: name.to_string(),
        role: if leader {
            crate::protocol::Role::Leader
        } else {
            crate::protocol::Role::Robot
        },
        drives: crate::protocol::Drives::Sim,
    }
}

/// Runs a scenario and reports on it, with the time series.
pub fn simulate(config: &SwarmConfig) -> Result<(Report, Vec<SeriesPoint>), String> {
    validate(config)?;
    let mut rng = Rng::new(config.seed);
    let omega = std::f64::consts::TAU / config.period_s;
    let new_table = |kappa: f64| {
        let mut t = QuorumTable::new(kappa, config.stale_s, config.prediction, None);
        t.mean_rule = config.mean_rule;
        t.silence_s = config.silence_s;
        t
    };
    let mut table = new_table(config.kappa);
    let mut robots: Vec<SimRobot> = Vec::new();
    let names: Vec<String> = (1..=config.robots).map(|i| format!("r{i}")).collect();
    let joiners: Vec<&str> = config
        .events
        .iter()
        .filter_map(|e| match e {
            Event::Join { robot, .. } => Some(robot.as_str()),
            _ => None,
        })
        .collect();
    let mut all_names = names.clone();
    for j in &joiners {
        if !all_names.iter().any(|n| n == j) {
            all_names.push((*j).to_string());
        }
    }
    if config.leader {
        all_names.insert(0, "music".into());
    }
    for (i, name) in all_names.iter().enumerate() {
        let leader = config.leader && i == 0;
        let offset = if leader {
            0.0
        } else {
            rng.symmetric(config.clock_offset_s)
        };
        // Drawn only where asked for, so that runs without drifting clocks
        // or without the estimate keep the random sequence they had before.
        let drift = if leader || config.clock_drift_ppm == 0.0 {
            0.0
        } else {
            rng.symmetric(config.clock_drift_ppm) * 1e-6
        };
        let rate = if leader {
            1.0
        } else {
            1.0 + rng.symmetric(config.clock_rate_error)
        };
        let phase = if config.uncoupled || leader {
            0.0
        } else {
            rng.unit() * config.scatter_rad
        };
        let mut core = AgentCore::new(config.period_s / rate, phase, offset);
        core.leader = leader;
        core.integrator = config.integrator;
        core.prediction = config.prediction;
        core.stale_s = config.stale_s;
        let joins_later = joiners.contains(&name.as_str());
        let status = if joins_later { Status::Absent } else { Status::Active };
        let id = i as u64 + 1;
        table.connect(id);
        table.handle(id, hello(name, leader), 0.0);
        robots.push(SimRobot {
            name: name.clone(),
            id,
            core,
            status,
            clock_offset_s: offset,
            clock_drift: drift,
            clock_samples: OffsetEstimator::over(config.pings),
            pings_sent: 0,
            last_clock_report: f64::NEG_INFINITY,
            next_ping: if config.clock_sync {
                rng.unit() * BURST_INTERVAL_S
            } else {
                f64::INFINITY
            },
            outbox: VecDeque::new(),
            inbox: VecDeque::new(),
            answer: None,
            answer_at: 0.0,
            up_free_at: 0.0,
            down_free_at: 0.0,
            next_send: rng.unit() / config.send_rate_hz,
            joined_before: !joins_later,
            reconnect_at: None,
            backoff: Backoff::new(),
            stepped_phase: None,
        });
    }
    for e in &config.events {
        let who = match e {
            Event::Fall { robot, .. } | Event::Leave { robot, .. } | Event::Join { robot, .. } => vec![robot.clone()],
            Event::Partition { robots: r, .. } => r.clone(),
            _ => vec![],
        };
        for w in who {
            if !robots.iter().any(|r| r.name == w) {
                return Err(format!("event {e:?} names `{w}`, which is not in the swarm"));
            }
        }
    }

    let mut events = config.events.clone();
    events.sort_by(|a, b| a.start().total_cmp(&b.start()));
    let mut pending_events: std::collections::VecDeque<Event> = events.iter().cloned().collect();
    let mut event_reports: Vec<EventReport> = Vec::new();

    let mut messages = Messages::default();
    let mut seq = 0u64;
    let broadcast_period = 1.0 / config.rate_hz;
    let mut next_broadcast = 0.0;
    let mut next_sample = 0.0;
    let mut series = Vec::new();
    let mut phases: Vec<f64> = Vec::with_capacity(robots.len());
    let steps = (config.duration_s / config.step_s).round() as u64;

    let in_outage = |t: f64| {
        events
            .iter()
            .any(|e| matches!(e, Event::Outage { from, to } if t >= *from && t < *to))
    };
    let partitioned = |name: &str, t: f64| {
        events
            .iter()
            .any(|e| matches!(e, Event::Partition { robots, from, to } if t >= *from && t < *to && robots.iter().any(|r| r == name)))
    };
    let delay = |rng: &mut Rng| -> Option<f64> {
        if rng.unit() < config.loss {
            return None;
        }
        Some((config.latency_s + rng.symmetric(config.jitter_s)).max(0.0))
    };
    let mut was_in_outage = false;

    for k in 0..=steps {
        let t = k as f64 * config.step_s;
        // Events due now.
        while pending_events.front().is_some_and(|e| e.start() <= t) {
            let Some(e) = pending_events.pop_front() else { break };
            match &e {
                Event::Fall { robot, .. } => {
                    if let Some(r) = robots.iter_mut().find(|r| &r.name == robot) {
                        let phase = rng.unit() * std::f64::consts::TAU;
                        let now = r.clock(t);
                        r.core.reset(phase, now);
                        r.status = Status::Joining { ready_at: None };
                        r.answer = None;
                        // It says hello again, so that its old state leaves
                        // the mean at once. Over TCP in the real thing: late
                        // but never lost.
                        seq += 1;
                        messages.sent += 1;
                        r.up_free_at = r.up_free_at.max(t + config.latency_s);
                        r.outbox.push_back(Delayed {
                            at: r.up_free_at,
                            seq,
                            msg: hello(&r.name, r.core.leader),
                        });
                    }
                }
                Event::Leave { robot, .. } => {
                    if let Some(r) = robots.iter_mut().find(|r| &r.name == robot) {
                        r.status = Status::Absent;
                        table.disconnect(r.id);
                    }
                }
                Event::Join { robot, .. } => {
                    if let Some(r) = robots.iter_mut().find(|r| &r.name == robot) {
                        r.status = Status::Joining { ready_at: None };
                        table.connect(r.id);
                        table.handle(r.id, hello(&r.name, r.core.leader), t);
                    }
                }
                Event::KappaAt { kappa, .. } => table.kappa = *kappa,
                Event::Outage { .. } | Event::Partition { .. } => {}
            }
            event_reports.push(EventReport {
                t_s: e.start(),
                kind: e.kind().into(),
                robot: e.robot().map(str::to_string),
                recovery_s: None,
            });
        }
        let outage = in_outage(t);
        if outage && !was_in_outage {
            // The server process is gone: every robot sees its connection
            // drop, runs at nominal speed (the agent clears its answer) and
            // tries to connect again on the agent's schedule.
            for r in robots.iter_mut().filter(|r| r.status != Status::Absent) {
                r.answer = None;
                r.inbox.clear();
                r.backoff.reset();
                r.reconnect_at = Some(t + r.backoff.next_wait_s());
            }
        }
        if was_in_outage && !outage {
            // The server comes back empty; each robot is in again at its
            // first try after this.
            table = new_table(table.kappa);
        }
        was_in_outage = outage;
        for r in robots.iter_mut() {
            while let Some(at) = r.reconnect_at.filter(|&at| at <= t) {
                if in_outage(at) {
                    r.reconnect_at = Some(at + r.backoff.next_wait_s());
                } else {
                    r.reconnect_at = None;
                    r.backoff.reset();
                    if r.status != Status::Absent {
                        table.connect(r.id);
                        table.handle(r.id, hello(&r.name, r.core.leader), t);
                    }
                }
            }
        }

        // The server: what has arrived on every robot's stream, then a
        // broadcast when due. Streams are taken one after the other; a
        // state's effect does not depend on the order between robots, and
        // pongs leave in the order their pings arrived.
        let mut pongs = Vec::new();
        for r in robots.iter_mut() {
            let id = r.id;
            arrived(&mut r.outbox, t, |at, seq, message| {
                if outage {
                    messages.dropped += 1;
                } else {
                    // A ping is answered the moment it arrives; the rest
                    // are taken at the step.
                    let now = if matches!(message, Message::Ping { .. }) { at } else { t };
                    if let Action::Reply(pong @ Message::Pong { .. }) = table.handle(id, message, now) {
                        pongs.push((at, seq, id, pong));
                    }
                    messages.delivered += 1;
                }
            });
        }
        pongs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (at, _, id, pong) in pongs {
            // Ids are positions + 1.
            let Some(r) = robots.get_mut((id as usize).wrapping_sub(1)).filter(|r| r.id == id) else {
                continue;
            };
            let d = delay(&mut rng).filter(|_| !partitioned(&r.name, t));
            if config.pings == PingPath::Datagram {
                post_datagram(&mut r.inbox, at, d, &mut seq, &mut messages, pong);
            } else {
                post(&mut r.inbox, &mut r.down_free_at, at, d, &mut seq, &mut messages, pong);
            }
        }
        if t + 1e-12 >= next_broadcast {
            next_broadcast += broadcast_period;
            if !outage {
                let mean = table.mean(t);
                for r in robots
                    .iter_mut()
                    .filter(|r| r.status != Status::Absent && r.reconnect_at.is_none() && !config.uncoupled)
                {
                    let d = delay(&mut rng).filter(|_| !partitioned(&r.name, t));
                    let msg = Message::Mean(mean);
                    post(&mut r.inbox, &mut r.down_free_at, t, d, &mut seq, &mut messages, msg);
                }
            }
        }

        // Every robot's loop.
        for r in robots.iter_mut() {
            r.stepped_phase = None;
            let local = r.local(t);
            let (offset, drift) = (r.clock_offset_s, r.clock_drift);
            let (answer, answer_at, samples) = (&mut r.answer, &mut r.answer_at, &mut r.clock_samples);
            arrived(&mut r.inbox, t, |at, _, m| {
                messages.delivered += 1;
                match m {
                    Message::Mean(m) if answer.is_none_or(|a| m.time >= a.time) => {
                        *answer = Some(m);
                        *answer_at = t;
                    }
                    Message::Pong { t: sent, server_t } => {
                        samples.add(PingSample {
                            sent,
                            server: server_t,
                            received: offset + at * (1.0 + drift),
                        });
                    }
                    _ => {}
                }
            });
            if config.clock_sync && !config.uncoupled && r.status != Status::Absent && t + 1e-12 >= r.next_ping {
                r.pings_sent += 1;
                r.next_ping = t + if r.pings_sent < PING_BURST {
                    BURST_INTERVAL_S
                } else {
                    config.pings.interval_s()
                };
                let d = delay(&mut rng).filter(|_| !partitioned(&r.name, t));
                let msg = Message::Ping { t: local };
                if config.pings == PingPath::Datagram {
                    post_datagram(&mut r.outbox, t, d, &mut seq, &mut messages, msg);
                } else {
                    post(&mut r.outbox, &mut r.up_free_at, t, d, &mut seq, &mut messages, msg);
                }
                if let Some(e) = r.clock_samples.latest().filter(|_| t - r.last_clock_report >= 1.0) {
                    r.last_clock_report = t;
                    let msg = Message::Clock(ClockReport::from_estimate(&e));
                    post(&mut r.outbox, &mut r.up_free_at, t, d, &mut seq, &mut messages, msg);
                }
            }
            let now = r.clock(t);
            match r.status {
                Status::Absent => continue,
                Status::Joining { ready_at: None } if config.uncoupled => {
                    // The NTP baseline has no group to join: a late robot
                    // starts its dance at phase 0 when it comes, a fallen one
                    // goes on from wherever its oscillator now is.
                    if r.joined_before {
                        r.core.reset(r.core.oscillator().phase(), now);
                    } else {
                        r.core.reset(0.0, now);
                    }
                    r.status = Status::Active;
                    r.joined_before = true;
                    continue;
                }
                Status::Joining { ready_at: None } => {
                    // The paper's initialization, once an answer is in.
                    let target = r
                        .answer
                        .and_then(|a| join_target(&a, now, omega, 1.0, config.prediction));
                    match (r.answer, target) {
                        (Some(_), Some(phi)) => {
                            r.core.reset(phi, now + 1.0);
                            r.status = Status::Joining {
                                ready_at: Some(t + 1.0),
                            };
                        }
                        (Some(_), None) => {
                            r.core.reset(r.core.oscillator().phase(), now);
                            r.status = Status::Active;
                        }
                        _ => {}
                    }
                    continue;
                }
                Status::Joining { ready_at: Some(ready) } => {
                    if t + 1e-12 < ready {
                        continue;
                    }
                    r.status = Status::Active;
                }
                Status::Active => {}
            }
            // As the agent: no answer for `silence_s`, and the robot runs free.
            let estimate = r.clock_samples.latest();
            let round_trip = estimate.map(|e| e.round_trip_s);
            r.core.stale_s = stale_limit(config.stale_s, round_trip);
            r.core.loop_delay_s = estimate.map(|e| e.typical_round_trip_s);
            let answer = if config.uncoupled || t - r.answer_at > silence_limit(config.silence_s, round_trip) {
                None
            } else {
                r.answer
            };
            let out = r.core.step(now, answer.as_ref());
            r.stepped_phase = Some(out.phase);
            if t + 1e-12 >= r.next_send && !config.uncoupled {
                r.next_send += 1.0 / config.send_rate_hz;
                let d = delay(&mut rng).filter(|_| !partitioned(&r.name, t));
                let msg = Message::State(out.state);
                post(&mut r.outbox, &mut r.up_free_at, t, d, &mut seq, &mut messages, msg);
            }
        }

        if t + 1e-12 >= next_sample {
            next_sample += config.sample_s;
            // The phase its step just gave (the same atan2, not taken twice).
            let phase = |r: &SimRobot| r.stepped_phase.unwrap_or_else(|| r.core.oscillator().phase());
            phases.clear();
            phases.extend(
                robots
                    .iter()
                    .filter(|r| r.status == Status::Active && !r.core.leader)
                    .map(phase),
            );
            let s = phase_spread(&phases, omega);
            let leader_phase = robots.iter().find(|r| r.core.leader).map(phase);
            series.push(SeriesPoint {
                t,
                members: phases.len(),
                rms_ms: s.rms_ms,
                max_ms: s.max_ms,
                order: s.order,
                mean_phase: s.mean_phase,
                leader_phase,
            });
        }
    }
    let followers = robots.iter().filter(|r| !r.core.leader).count();
    let report = report::build(config, omega, followers, &series, event_reports, messages);
    Ok((report, series))
}

/// The largest lab: robots.
pub const MAX_ROBOTS: usize = 100_000;

/// Every option within a range the simulation can run (`crate::bounds`):
/// named as typed, in the unit typed (ms where the option takes ms).
fn validate(c: &SwarmConfig) -> Result<(), String> {
    use crate::bounds::{self, check};
    let run = || -> Result<(), bounds::OutOfRange> {
        check("--period", c.period_s, bounds::PERIOD_S, " s")?;
        check("--duration", c.duration_s, 0.001..=1e6, " s")?;
        check("--step", c.step_s * 1e3, 0.01..=1000.0, " ms")?;
        bounds::rate("--send-rate", c.send_rate_hz)?;
        bounds::rate("--rate", c.rate_hz)?;
        bounds::limit("--stale", c.stale_s)?;
        bounds::limit("--silence", c.silence_s)?;
        check("--epsilon-ms", c.epsilon_ms, 0.001..=1e6, " ms")?;
        check("--hold", c.hold_s, 0.0..=1e6, " s")?;
        check("the sample interval", c.sample_s, 0.001..=60.0, " s")?;
        check("--kappa", c.kappa, bounds::KAPPA, "")?;
        check("--latency", c.latency_s * 1e3, 0.0..=60_000.0, " ms")?;
        check("--jitter", c.jitter_s * 1e3, 0.0..=60_000.0, " ms")?;
        check("--clock-offset", c.clock_offset_s * 1e3, 0.0..=86_400_000.0, " ms")?;
        check("--clock-drift-ppm", c.clock_drift_ppm, 0.0..=100_000.0, " ppm")?;
        check("--clock-rate-error", c.clock_rate_error * 100.0, 0.0..=50.0, " %")?;
        check("--loss", c.loss, 0.0..=1.0, "")?;
        check("--scatter", c.scatter_rad, 0.0..=1_000.0, " rad")?;
        check("--robots", c.robots as f64, 0.0..=MAX_ROBOTS as f64, "")?;
        Ok(())
    };
    run().map_err(|e| e.to_string())?;
    if c.robots == 0 && !c.events.iter().any(|e| matches!(e, Event::Join { .. })) {
        return Err("--robots must be at least 1".into());
    }
    if c.duration_s / c.step_s > 1e8 {
        return Err("--duration / --step is over 10⁸ steps".into());
    }
    Ok(())
}

/// Phase difference `a − b` wrapped, in ms at speed ω.
pub(crate) fn lag_ms(a: f64, b: f64, omega: f64) -> f64 {
    wrap_angle(a - b) / omega * 1000.0
}
