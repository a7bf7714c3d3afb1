//! Every message of the protocol: one enum, one parser, one formatter,
//! shared by the server, the robots and the studio.

use std::fmt::{self, Write as _};

use thiserror::Error;

use crate::sync::{GroupMean, TimedState, Vec2};

/// The longest message the server accepts, terminator excluded, in bytes:
/// anything longer is an error. (What the server writes may be longer: see
/// [`MAX_SERVER_LINE_LEN`].)
pub const MAX_MESSAGE_LEN: usize = 256;

/// The longest line a server writes, and so what a client accepts: a peer
/// line with a 32-character name and ten numbers of up to 24 characters
/// each runs to about 330 bytes.
pub const MAX_SERVER_LINE_LEN: usize = 512;

/// The longest participant name, in bytes.
pub const MAX_NAME_LEN: usize = 32;

/// The longest operator token, in bytes.
pub const MAX_TOKEN_LEN: usize = 64;

/// A robot's state, `time:x:ẋ:y:ẏ;` (the paper's message to the server).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateMsg {
    /// Time the state was computed, Unix seconds on the shared clock.
    pub time: f64,
    /// x.
    pub x: f64,
    /// ẋ (the free flow at the state).
    pub dx: f64,
    /// y.
    pub y: f64,
    /// ẏ.
    pub dy: f64,
}

impl StateMsg {
    /// As a timed state of the sync core.
    pub fn timed(&self) -> TimedState {
        TimedState {
            time: self.time,
            pos: Vec2::new(self.x, self.y),
            vel: Vec2::new(self.dx, self.dy),
        }
    }

    /// From a timed state of the sync core.
    pub fn from_timed(s: &TimedState) -> Self {
        Self {
            time: s.time,
            x: s.pos.x,
            dx: s.vel.x,
            y: s.pos.y,
            dy: s.vel.y,
        }
    }
}

/// The server's answer, `time:m_x:ṁ_x:m_y:ṁ_y:N:κ;`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanMsg {
    /// Time the mean was evaluated at (time₂).
    pub time: f64,
    /// m_x.
    pub mx: f64,
    /// ṁ_x.
    pub dmx: f64,
    /// m_y.
    pub my: f64,
    /// ṁ_y.
    pub dmy: f64,
    /// Number of fresh participants in the mean.
    pub n: u32,
    /// The coupling strength κ.
    pub kappa: f64,
}

impl MeanMsg {
    /// As a group mean of the sync core.
    pub fn group_mean(&self) -> GroupMean {
        GroupMean {
            time: self.time,
            pos: Vec2::new(self.mx, self.my),
            vel: Vec2::new(self.dmx, self.dmy),
            n: self.n,
        }
    }

    /// From a group mean and κ.
    pub fn from_mean(m: &GroupMean, kappa: f64) -> Self {
        Self {
            time: m.time,
            mx: m.pos.x,
            dmx: m.vel.x,
            my: m.pos.y,
            dmy: m.vel.y,
            n: m.n,
            kappa,
        }
    }
}

/// What a participant is in the quorum.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    /// A follower: counted in the mean and pulled by it.
    Robot,
    /// The leader (the music): counted in the mean, never pulled.
    Leader,
    /// Watches the quorum; sends no state.
    Observer,
    /// Steers the server (κ, stop) with the operator token.
    Operator,
}

impl Role {
    /// The word on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Robot => "robot",
            Self::Leader => "leader",
            Self::Observer => "observer",
            Self::Operator => "operator",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "robot" => Self::Robot,
            "leader" => Self::Leader,
            "observer" => Self::Observer,
            "operator" => Self::Operator,
            _ => return None,
        })
    }
}

/// What a participant moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Drives {
    /// Nothing physical: the studio, an observer, the music.
    None,
    /// A simulated robot.
    Sim,
    /// A robot agent that records its joint commands to a file.
    Trace,
    /// A real NAO.
    Nao,
}

impl Drives {
    /// The word on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Sim => "sim",
            Self::Trace => "trace",
            Self::Nao => "nao",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "none" => Self::None,
            "sim" => Self::Sim,
            "trace" => Self::Trace,
            "nao" => Self::Nao,
            _ => return None,
        })
    }
}

/// Where a participant is in the dance: cycle `cycle` at phase `phase`, at
/// shared time `time`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleMsg {
    /// Shared-clock time.
    pub time: f64,
    /// The oscillator cycle index.
    pub cycle: i64,
    /// The phase, [0, 2π).
    pub phase: f64,
    /// Its phase speed now, rad/s, where it is not the nominal 2π/T: the
    /// music's leader on a song whose tempo moves (`cycle:TIME:K:PHI:OMEGA`).
    /// Followers take the leader's, so that they do not lag it by
    /// Δω/(ωκ) while the tempo changes (a coherent group feels the leader
    /// through ωκ·(L − X)).
    pub omega: Option<f64>,
}

/// A NAO's posture as its fall manager reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Posture {
    /// On its feet.
    Standing,
    /// It fell.
    Fallen,
    /// Not known (no NAOqi, or the robot does not say).
    Unknown,
}

impl Posture {
    /// The wire word.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Standing => "standing",
            Self::Fallen => "fallen",
            Self::Unknown => "unknown",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        match s {
            "standing" => Some(Self::Standing),
            "fallen" => Some(Self::Fallen),
            "unknown" => Some(Self::Unknown),
            _ => None,
        }
    }
}

/// What a real robot says of its body, about once a second
/// (`telemetry:BATTERY:HOTTEST_C:JOINT:STIFFNESS:POSTURE:LINK;`, `-` where
/// it does not know).
#[derive(Debug, Clone, PartialEq)]
pub struct Telemetry {
    /// Battery charge, 0 to 1.
    pub battery: Option<f64>,
    /// The hottest joint's temperature, °C, and that joint (a NAO joint name).
    pub hottest: Option<(f64, String)>,
    /// The body's mean stiffness, 0 to 1.
    pub stiffness: Option<f64>,
    /// Standing or fallen.
    pub posture: Posture,
    /// Whether the agent reaches NAOqi.
    pub link_up: bool,
}

/// What the operator cues (`cue:TOKEN:…;`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cue {
    /// `arm`: every robot to the dance's first pose, and hold it.
    Arm,
    /// `start:TIME`: the dance starts for everyone at server time TIME (or
    /// the group's first cycle start after it).
    Start(f64),
    /// `end`: the show is over; every robot back to the first pose.
    End,
}

/// Where the show stands, as the server tells everyone (`show:…;`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ShowCue {
    /// `armed:TIME` — armed at server time TIME: hold the first pose.
    Armed(f64),
    /// `start:TIME:K` — the dance's time 0 is the start of the group's
    /// cycle K, at server time TIME: before it hold the first pose, from it
    /// dance cycle k − K.
    Start {
        /// Server time of the start.
        time: f64,
        /// The group's cycle that begins there.
        cycle: i64,
    },
    /// `ended:TIME` — ended at server time TIME: hold the first pose.
    Ended(f64),
}

impl CycleMsg {
    /// The largest phase a cycle report may carry: just under 2π.
    pub const MAX_PHASE: f64 = std::f64::consts::TAU - 1e-12;

    /// The cycle that a participant at phase `phase` (any range) is in at
    /// shared time `now`, by this message, for period `period_s`: the
    /// sender's turn count carried to `now`, less the participant's part of
    /// a turn, to the nearest whole cycle. Right while the two phases are
    /// within half a cycle of each other.
    pub fn cycle_at(&self, now: f64, phase: f64, period_s: f64) -> Option<i64> {
        let tau = std::f64::consts::TAU;
        let turns = self.cycle as f64 + self.phase / tau + (now - self.time) / period_s;
        let k = (turns - phase.rem_euclid(tau) / tau).round();
        (k.is_finite() && period_s > 0.0 && k.abs() < 1e15).then_some(k as i64)
    }
}

/// A participant's clock against the server's, as it measured it with
/// ping/pong: `clock:OFFSET:UNCERTAINTY:RTT:PPM;`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockReport {
    /// Server minus local clock, s.
    pub offset_s: f64,
    /// ± s.
    pub uncertainty_s: f64,
    /// The shortest round trip it has seen, s.
    pub round_trip_s: f64,
    /// How fast the server's clock runs against its own, ppm.
    pub drift_ppm: f64,
}

impl ClockReport {
    /// The report of an estimate.
    pub fn from_estimate(e: &crate::sync::clock_offset::OffsetEstimate) -> Self {
        Self {
            offset_s: e.offset_s,
            uncertainty_s: e.uncertainty_s,
            round_trip_s: e.round_trip_s,
            drift_ppm: e.drift_ppm,
        }
    }
}

/// One participant as the server streams it to observers.
#[derive(Debug, Clone, PartialEq)]
pub struct PeerMsg {
    /// The server's id for the connection.
    pub id: u64,
    /// The participant's name (from its hello, or `anon-ID`).
    pub name: String,
    /// Its role.
    pub role: Role,
    /// What it drives.
    pub drives: Drives,
    /// Seconds since the server received its latest state (server clock).
    pub age_s: f64,
    /// Its latest state.
    pub state: StateMsg,
    /// Its clock against the server's, if it reported one.
    pub clock: Option<ClockReport>,
}

/// A connection whose states the server has refused, for the operator.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RefusedMsg {
    /// The server's id for the connection.
    pub id: u64,
    /// The name it said hello with (unproven where it is not admitted).
    pub name: String,
    /// States refused on this connection so far.
    pub count: u64,
}

impl PeerMsg {
    /// The participant's phase at shared time `t`: its state carried along
    /// its rotation from the time it was computed. Phases of peers whose
    /// states were computed at different moments are only comparable this
    /// way.
    pub fn phase_at(&self, t: f64) -> f64 {
        self.state
            .timed()
            .predicted(crate::sync::Prediction::Rotation, t)
            .0
            .phase()
    }
}

/// Why a message was refused, as the error reply names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorCode {
    /// Not a message of the protocol.
    Malformed,
    /// Longer than [`MAX_MESSAGE_LEN`].
    TooLong,
    /// A number that is NaN or infinite.
    NonFinite,
    /// The wrong number of fields for the message.
    FieldCount,
    /// An operator command with a missing or wrong token.
    Unauthorized,
    /// Allowed in the protocol but not in this role or state.
    Refused,
    /// Well formed, but no oscillator could have sent it
    /// (`sync::plausible`).
    Implausible,
    /// A hello with the name of another participant still taking part.
    NameInUse,
}

impl ErrorCode {
    /// The word on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Malformed => "malformed",
            Self::TooLong => "too-long",
            Self::NonFinite => "non-finite",
            Self::FieldCount => "field-count",
            Self::Unauthorized => "unauthorized",
            Self::Refused => "refused",
            Self::Implausible => "implausible",
            Self::NameInUse => "name-in-use",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "malformed" => Self::Malformed,
            "too-long" => Self::TooLong,
            "non-finite" => Self::NonFinite,
            "field-count" => Self::FieldCount,
            "unauthorized" => Self::Unauthorized,
            "refused" => Self::Refused,
            "implausible" => Self::Implausible,
            "name-in-use" => Self::NameInUse,
            _ => return None,
        })
    }
}

/// Every message of the protocol.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// `time:x:ẋ:y:ẏ;` — a participant's state (version 1).
    State(StateMsg),
    /// `time:m_x:ṁ_x:m_y:ṁ_y:N:κ;` — the group mean (version 1).
    Mean(MeanMsg),
    /// `hello:NAME:ROLE:DRIVES;` — who is on this connection.
    Hello {
        /// Name, `[A-Za-z0-9_.-]`, 1 to 32 bytes.
        name: String,
        /// Role.
        role: Role,
        /// What it drives.
        drives: Drives,
    },
    /// `kappa:TOKEN:K;` — the operator sets κ (finite, ≥ 0).
    SetKappa {
        /// The operator token.
        token: String,
        /// New κ.
        kappa: f64,
    },
    /// `stop:TOKEN;` — the operator stops the server.
    Stop {
        /// The operator token.
        token: String,
    },
    /// `estop:TOKEN;` — the operator's emergency stop: every robot to its
    /// safe rest at once, latched until released.
    EStop {
        /// The operator token.
        token: String,
    },
    /// `release:TOKEN;` — the operator releases the emergency stop.
    Release {
        /// The operator token.
        token: String,
    },
    /// `halt:TIME:NAME;` — the server to every connection that said hello,
    /// with every broadcast while an emergency stop is latched: since
    /// server time TIME, by the operator NAME.
    Halt {
        /// Server time the stop was latched.
        time: f64,
        /// The operator's name (its hello's).
        by: String,
    },
    /// `cue:TOKEN:arm;`, `cue:TOKEN:start:TIME;`, `cue:TOKEN:end;` — the
    /// operator steers the show.
    Cue {
        /// The operator token.
        token: String,
        /// What.
        cue: Cue,
    },
    /// `show:armed:TIME;`, `show:start:TIME:K;`, `show:ended:TIME;` — the
    /// server to everyone who said hello, with each broadcast once the show
    /// is cued.
    Show(ShowCue),
    /// `telemetry:…;` from a robot; `telemetry:ID:…;` relayed to watchers
    /// with the peers (ID the server's id for the robot's connection).
    Telemetry {
        /// The connection, in the relay.
        id: Option<u64>,
        /// What the robot says.
        body: Box<Telemetry>,
    },
    /// `identify:TOKEN:NAME;` — the operator asks the robot named NAME to
    /// show itself (its eyes blink).
    Identify {
        /// The operator token.
        token: String,
        /// Which robot.
        name: String,
    },
    /// `blink:NAME:UNTIL;` — the server to everyone who said hello, with
    /// each broadcast until server time UNTIL: the robot named NAME blinks.
    Blink {
        /// Which robot.
        name: String,
        /// Until when (server time).
        until: f64,
    },
    /// `commanded:TIME:NAME:WHAT;` — the server to watchers with the peers:
    /// the latest operator command it honoured, at server time TIME, by the
    /// operator NAME (its hello's): `kappa=K`, `estop`, `release`,
    /// `cue-arm`, `cue-start`, `cue-end`, `identify=ROBOT`.
    Commanded {
        /// Server time.
        time: f64,
        /// The operator's name.
        by: String,
        /// What it did.
        what: String,
    },
    /// `watch;` — subscribe to the peer stream.
    Watch,
    /// `peer:ID:NAME:ROLE:DRIVES:AGE:time:x:ẋ:y:ẏ;` — one participant, sent
    /// to observers before each mean.
    /// (Boxed: the widest message, it would make every other one as wide,
    /// and the swarm lab moves millions of them through its queues.)
    Peer(Box<PeerMsg>),
    /// `refused:ID:NAME:COUNT;` — a connection whose states the server
    /// refused (implausible, or sent without admission), sent to observers
    /// with the peers.
    Refused(RefusedMsg),
    /// `ok:WHAT;` — an operator command was honoured.
    Ok {
        /// The command word (`kappa`, `stop`).
        what: String,
    },
    /// `error:CODE:TEXT;` — a message was refused; TEXT quotes it, sanitized.
    Error {
        /// Why.
        code: ErrorCode,
        /// What was refused, with `:` `;` and non-printable bytes replaced.
        text: String,
    },
    /// `cycle:TIME:K:PHI;` — at shared time TIME the sender was in
    /// oscillator cycle K (an integer) at phase PHI ∈ [0, 2π). A robot or
    /// the leader sends it with its state; the server relays the group's
    /// (the leader's, else the longest-running member's) after each mean, to
    /// every connection that said hello.
    Cycle(CycleMsg),
    /// `ping:T;` — the sender's clock at sending.
    Ping {
        /// Sender's time.
        t: f64,
    },
    /// `pong:T:S;` — T echoed, S the answering side's clock.
    Pong {
        /// The ping's time, echoed.
        t: f64,
        /// The answering side's time at receipt.
        server_t: f64,
    },
    /// `uping:TOKEN:T;` — a ping as a UDP datagram to the server's port
    /// (`protocol::datagram`): TOKEN a participant's random hex, T its clock
    /// at sending.
    DatagramPing {
        /// The sender's token, echoed.
        token: String,
        /// Sender's time.
        t: f64,
    },
    /// `upong:TOKEN:T:S;` — the server's answer to a `uping`, sent back to
    /// where it came from: TOKEN and T echoed, S the server's clock.
    DatagramPong {
        /// The ping's token.
        token: String,
        /// The ping's time.
        t: f64,
        /// The server's time at receipt.
        server_t: f64,
    },
    /// `udp:TOKEN;` — over the connection: this participant's datagrams
    /// (`protocol::datagram`) carry TOKEN, and its means are to go back the
    /// way its states come. Answered `ok:udp`.
    Udp {
        /// The participant's random hex, as its datagrams carry it.
        token: String,
    },
    /// `multicast;` — over the connection: while this participant's states
    /// come by datagram, its means may go to the server's multicast group
    /// instead of its own address. Answered with the group
    /// ([`Message::Group`]), or `ok:unicast` where the server has none.
    JoinGroup,
    /// `multicast:GROUP:PORT:ID;` — the server's answer to `multicast;`:
    /// each broadcast goes once to GROUP:PORT (IPv4), in an envelope that
    /// carries ID, from the server's UDP port.
    Group {
        /// The group and its port.
        group: std::net::SocketAddrV4,
        /// What the group's envelopes carry instead of a token.
        id: String,
    },
    /// `unicast;` — over the connection: the means back to this
    /// participant's own address (or its connection), not the group.
    /// Answered `ok:unicast`.
    LeaveGroup,
    /// `dgram:TOKEN;` — the first message of a datagram of messages for, or
    /// from, the connection that holds TOKEN (states and cycles to the
    /// server; the mean and what rides with it back).
    Envelope {
        /// The connection's token.
        token: String,
    },
    /// `clock:OFFSET:UNCERTAINTY:RTT:PPM;` — a participant's clock against
    /// the server's.
    Clock(ClockReport),
    /// `challenge:NONCE;` — a server with a show key opens each connection
    /// with a fresh nonce (hex, [`super::auth`]).
    Challenge {
        /// The nonce.
        nonce: String,
    },
    /// `auth:PROOF;` — after a hello, the proof that the participant holds
    /// the show key (hex HMAC-SHA-256, [`super::auth`]).
    Auth {
        /// The proof.
        proof: String,
    },
}

/// Why a message could not be parsed. Each variant carries the offending
/// text (truncated to a readable length).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ParseError {
    /// Longer than [`MAX_MESSAGE_LEN`].
    #[error("message of {len} bytes exceeds the {max}-byte cap: `{text}`")]
    TooLong {
        /// Its length.
        len: usize,
        /// The cap.
        max: usize,
        /// Its start.
        text: String,
    },
    /// A byte that is not printable ASCII.
    #[error("message is not printable ASCII: `{text}`")]
    NotAscii {
        /// The message, sanitized.
        text: String,
    },
    /// A field that should be a number is not one.
    #[error("field {field} is not a number: `{value}` in `{text}`")]
    NotANumber {
        /// Field index, from 1.
        field: usize,
        /// The field.
        value: String,
        /// The message.
        text: String,
    },
    /// A number that is NaN or infinite.
    #[error("field {field} is not finite: `{value}` in `{text}`")]
    NonFinite {
        /// Field index, from 1.
        field: usize,
        /// The field.
        value: String,
        /// The message.
        text: String,
    },
    /// The wrong number of fields.
    #[error("expected {expected} fields, found {found}: `{text}`")]
    FieldCount {
        /// What the message needs.
        expected: &'static str,
        /// What it had.
        found: usize,
        /// The message.
        text: String,
    },
    /// An unknown word or a bad value.
    #[error("{what}: `{text}`")]
    Invalid {
        /// What is wrong.
        what: String,
        /// The message.
        text: String,
    },
}

impl ParseError {
    /// The error code to reply with.
    pub fn code(&self) -> ErrorCode {
        match self {
            Self::TooLong { .. } => ErrorCode::TooLong,
            Self::NonFinite { .. } => ErrorCode::NonFinite,
            Self::FieldCount { .. } => ErrorCode::FieldCount,
            Self::NotAscii { .. } | Self::NotANumber { .. } | Self::Invalid { .. } => ErrorCode::Malformed,
        }
    }

    /// The error reply for it.
    pub fn reply(&self) -> Message {
        Message::Error {
            code: self.code(),
            text: sanitize(&self.to_string()),
        }
    }
}

/// Text made safe to carry inside a field: printable ASCII without `:` or
/// `;`, at most 160 bytes.
pub fn sanitize(s: &str) -> String {
    field_safe(s).take(160).collect()
}

/// `s` with `:` and `;` as `|` and any other byte that is not printable
/// ASCII as `?`: safe inside a field, and unchanged if it already was.
fn field_safe(s: &str) -> impl Iterator<Item = char> + '_ {
    s.chars().map(|c| match c {
        ':' | ';' => '|',
        c if c.is_ascii_graphic() || c == ' ' => c,
        _ => '?',
    })
}

fn quote(bytes: &[u8]) -> String {
    let shown = redacted(bytes);
    sanitize(&String::from_utf8_lossy(&shown[..shown.len().min(80)]))
}

/// The words whose first field is a secret: the operator token, the proof.
const SECRET_FIELD_WORDS: [&[u8]; 7] = [
    b"kappa:",
    b"stop:",
    b"estop:",
    b"release:",
    b"cue:",
    b"identify:",
    b"auth:",
];

/// `body` as an error may show it: the secret field of a `kappa`, `stop`,
/// `estop`, `release`, `cue` or `auth` message replaced by `<hidden>`, so that no token reaches a
/// log or an error reply however the message is malformed.
fn redacted(body: &[u8]) -> std::borrow::Cow<'_, [u8]> {
    let Some(word) = SECRET_FIELD_WORDS.iter().find(|w| body.starts_with(w)) else {
        return std::borrow::Cow::Borrowed(body);
    };
    let rest = &body[word.len()..];
    let tail = rest.iter().position(|&b| b == b':').map_or(&[][..], |i| &rest[i..]);
    let mut shown = word.to_vec();
    shown.extend_from_slice(b"<hidden>");
    shown.extend_from_slice(tail);
    std::borrow::Cow::Owned(shown)
}

fn number(fields: &[&str], i: usize, text: &str) -> Result<f64, ParseError> {
    let value = fields[i];
    let bad = || ParseError::NotANumber {
        field: i + 1,
        value: value.into(),
        text: text.into(),
    };
    // Rust's float parser accepts `inf`, `NaN` and `infinity`, and an
    // overflowing decimal becomes infinite: all are refused as non-finite.
    let v: f64 = value.parse().map_err(|_| bad())?;
    if !v.is_finite() {
        return Err(ParseError::NonFinite {
            field: i + 1,
            value: value.into(),
            text: text.into(),
        });
    }
    Ok(v)
}

fn count(fields: &[&str], i: usize, text: &str) -> Result<u32, ParseError> {
    fields[i].parse().map_err(|_| ParseError::NotANumber {
        field: i + 1,
        value: fields[i].into(),
        text: text.into(),
    })
}

/// The four fields from `fields[first]` on as a clock report.
fn clock_report(fields: &[&str], first: usize, text: &str) -> Result<ClockReport, ParseError> {
    let report = ClockReport {
        offset_s: number(fields, first, text)?,
        uncertainty_s: number(fields, first + 1, text)?,
        round_trip_s: number(fields, first + 2, text)?,
        drift_ppm: number(fields, first + 3, text)?,
    };
    if report.uncertainty_s < 0.0 || report.round_trip_s < 0.0 {
        return Err(ParseError::Invalid {
            what: "a clock's uncertainty and round trip cannot be negative".into(),
            text: text.into(),
        });
    }
    Ok(report)
}

fn expect_fields(fields: &[&str], n: usize, expected: &'static str, text: &str) -> Result<(), ParseError> {
    if fields.len() == n {
        Ok(())
    } else {
        Err(ParseError::FieldCount {
            expected,
            found: fields.len(),
            text: text.into(),
        })
    }
}

/// Whether `s` may name a participant: 1 to [`MAX_NAME_LEN`] of
/// `[A-Za-z0-9_.-]`.
pub fn valid_name(s: &str) -> bool {
    !s.is_empty() && s.len() <= MAX_NAME_LEN && s.bytes().all(|b| b.is_ascii_alphanumeric() || b"_.-".contains(&b))
}

fn valid_token(s: &str) -> bool {
    !s.is_empty() && s.len() <= MAX_TOKEN_LEN && s.bytes().all(|b| b.is_ascii_graphic() && b != b':' && b != b';')
}

impl Message {
    /// Parses one message: `body` is the text between terminators, without
    /// the `;` and without surrounding whitespace.
    pub fn parse(body: &[u8]) -> Result<Self, ParseError> {
        Self::parse_within(body, MAX_MESSAGE_LEN)
    }

    /// Parses one message of at most `max_len` bytes: [`MAX_MESSAGE_LEN`]
    /// for what the server reads, [`MAX_SERVER_LINE_LEN`] for what a client
    /// reads from it.
    pub fn parse_within(body: &[u8], max_len: usize) -> Result<Self, ParseError> {
        if body.len() > max_len {
            return Err(ParseError::TooLong {
                len: body.len(),
                max: max_len,
                text: quote(body),
            });
        }
        if !body.iter().all(|b| b.is_ascii_graphic() || *b == b' ') {
            return Err(ParseError::NotAscii { text: quote(body) });
        }
        // Checked above: printable ASCII is UTF-8.
        let text = std::str::from_utf8(body).map_err(|_| ParseError::NotAscii { text: quote(body) })?;
        let fields: Vec<&str> = text.split(':').collect();
        // Errors show the message with any secret hidden; the fields above
        // still read the original.
        // (Borrowed, not copied, but for a secret: this runs for every
        // state of every robot.)
        let shown = redacted(body);
        let text: &str = std::str::from_utf8(&shown).unwrap_or_default();
        let head = fields[0];
        let starts_with_word = head.bytes().next().is_some_and(|b| b.is_ascii_alphabetic());
        if !starts_with_word {
            let f = |i| number(&fields, i, text);
            return match fields.len() {
                5 => Ok(Self::State(StateMsg {
                    time: f(0)?,
                    x: f(1)?,
                    dx: f(2)?,
                    y: f(3)?,
                    dy: f(4)?,
                })),
                7 => {
                    let kappa = f(6)?;
                    let mean = MeanMsg {
                        time: f(0)?,
                        mx: f(1)?,
                        dmx: f(2)?,
                        my: f(3)?,
                        dmy: f(4)?,
                        n: count(&fields, 5, text)?,
                        kappa,
                    };
                    Ok(Self::Mean(mean))
                }
                found => Err(ParseError::FieldCount {
                    expected: "5 (state) or 7 (mean)",
                    found,
                    text: text.into(),
                }),
            };
        }
        let invalid = |what: &str| ParseError::Invalid {
            what: what.into(),
            text: text.into(),
        };
        let token = |field: &str| {
            if super::auth::valid_hex(field) {
                Ok(field.to_string())
            } else {
                Err(invalid("a datagram token is 2 to 128 lowercase hex characters"))
            }
        };
        match head {
            "hello" => {
                expect_fields(&fields, 4, "4 (hello:NAME:ROLE:DRIVES)", text)?;
                if !valid_name(fields[1]) {
                    return Err(invalid("name must be 1 to 32 of [A-Za-z0-9_.-]"));
                }
                let role = Role::parse(fields[2])
                    .ok_or_else(|| invalid("role must be robot, leader, observer or operator"))?;
                let drives =
                    Drives::parse(fields[3]).ok_or_else(|| invalid("drives must be none, sim, trace or nao"))?;
                Ok(Self::Hello {
                    name: fields[1].into(),
                    role,
                    drives,
                })
            }
            "kappa" => {
                expect_fields(&fields, 3, "3 (kappa:TOKEN:K)", text)?;
                if !valid_token(fields[1]) {
                    return Err(invalid("token must be 1 to 64 printable bytes"));
                }
                let kappa = number(&fields, 2, text)?;
                if kappa < 0.0 {
                    return Err(invalid("kappa must be zero or positive"));
                }
                Ok(Self::SetKappa {
                    token: fields[1].into(),
                    kappa,
                })
            }
            "stop" => {
                expect_fields(&fields, 2, "2 (stop:TOKEN)", text)?;
                if !valid_token(fields[1]) {
                    return Err(invalid("token must be 1 to 64 printable bytes"));
                }
                Ok(Self::Stop {
                    token: fields[1].into(),
                })
            }
            "estop" | "release" => {
                let expected = if head == "estop" {
                    "2 (estop:TOKEN)"
                } else {
                    "2 (release:TOKEN)"
                };
                expect_fields(&fields, 2, expected, text)?;
                if !valid_token(fields[1]) {
                    return Err(invalid("token must be 1 to 64 printable bytes"));
                }
                let token = fields[1].into();
                Ok(if head == "estop" {
                    Self::EStop { token }
                } else {
                    Self::Release { token }
                })
            }
            "cue" => {
                if fields.len() != 4 {
                    expect_fields(
                        &fields,
                        3,
                        "3 (cue:TOKEN:arm, cue:TOKEN:end) or 4 (cue:TOKEN:start:TIME)",
                        text,
                    )?;
                }
                if !valid_token(fields[1]) {
                    return Err(invalid("token must be 1 to 64 printable bytes"));
                }
                let cue = match (fields[2], fields.len()) {
                    ("arm", 3) => Cue::Arm,
                    ("end", 3) => Cue::End,
                    ("start", 4) => Cue::Start(number(&fields, 3, text)?),
                    _ => return Err(invalid("the cue is arm, start:TIME or end")),
                };
                Ok(Self::Cue {
                    token: fields[1].into(),
                    cue,
                })
            }
            "show" => {
                if fields.len() != 4 {
                    expect_fields(
                        &fields,
                        3,
                        "3 (show:armed:TIME, show:ended:TIME) or 4 (show:start:TIME:K)",
                        text,
                    )?;
                }
                let time = number(&fields, 2, text)?;
                let cue = match (fields[1], fields.len()) {
                    ("armed", 3) => ShowCue::Armed(time),
                    ("ended", 3) => ShowCue::Ended(time),
                    ("start", 4) => ShowCue::Start {
                        time,
                        cycle: fields[3]
                            .parse()
                            .map_err(|_| invalid("the start's cycle must be an integer"))?,
                    },
                    _ => return Err(invalid("the show is armed:TIME, start:TIME:K or ended:TIME")),
                };
                Ok(Self::Show(cue))
            }
            "telemetry" => {
                let id = match fields.len() {
                    7 => None,
                    8 => Some(fields[1].parse::<u64>().map_err(|_| ParseError::NotANumber {
                        field: 2,
                        value: fields[1].into(),
                        text: text.into(),
                    })?),
                    _ => {
                        expect_fields(
                            &fields,
                            7,
                            "7 (telemetry:BATTERY:HOTTEST_C:JOINT:STIFFNESS:POSTURE:LINK) or 8 (with the ID)",
                            text,
                        )?;
                        None
                    }
                };
                let o = usize::from(id.is_some());
                let maybe = |i: usize| -> Result<Option<f64>, ParseError> {
                    if fields[i] == "-" {
                        Ok(None)
                    } else {
                        number(&fields, i, text).map(Some)
                    }
                };
                let unit = |v: Option<f64>, what: &str| match v {
                    Some(x) if !(0.0..=1.0).contains(&x) => Err(invalid(&format!("{what} must be 0 to 1"))),
                    _ => Ok(v),
                };
                let battery = unit(maybe(1 + o)?, "the battery")?;
                let stiffness = unit(maybe(4 + o)?, "the stiffness")?;
                let hottest = match (maybe(2 + o)?, fields[3 + o]) {
                    (None, "-") => None,
                    (Some(c), joint) if crate::choreo::Joint::from_name(joint).is_some() => {
                        if !(-50.0..=200.0).contains(&c) {
                            return Err(invalid("a joint temperature must be -50 to 200 °C"));
                        }
                        Some((c, joint.to_string()))
                    }
                    _ => {
                        return Err(invalid(
                            "the hottest joint is a temperature and a NAO joint, or - and -",
                        ))
                    }
                };
                let posture = Posture::parse(fields[5 + o])
                    .ok_or_else(|| invalid("posture must be standing, fallen or unknown"))?;
                let link_up = match fields[6 + o] {
                    "up" => true,
                    "down" => false,
                    _ => return Err(invalid("the link must be up or down")),
                };
                Ok(Self::Telemetry {
                    id,
                    body: Box::new(Telemetry {
                        battery,
                        hottest,
                        stiffness,
                        posture,
                        link_up,
                    }),
                })
            }
            "identify" => {
                expect_fields(&fields, 3, "3 (identify:TOKEN:NAME)", text)?;
                if !valid_token(fields[1]) {
                    return Err(invalid("token must be 1 to 64 printable bytes"));
                }
                if !valid_name(fields[2]) {
                    return Err(invalid("name must be 1 to 32 of [A-Za-z0-9_.-]"));
                }
                Ok(Self::Identify {
                    token: fields[1].into(),
                    name: fields[2].into(),
                })
            }
            "commanded" => {
                expect_fields(&fields, 4, "4 (commanded:TIME:NAME:WHAT)", text)?;
                if !valid_name(fields[2]) {
                    return Err(invalid("name must be 1 to 32 of [A-Za-z0-9_.-]"));
                }
                let what = fields[3];
                if what.is_empty()
                    || what.len() > 64
                    || !what.bytes().all(|b| b.is_ascii_alphanumeric() || b"_.=+-".contains(&b))
                {
                    return Err(invalid("what must be 1 to 64 of [A-Za-z0-9_.=+-]"));
                }
                Ok(Self::Commanded {
                    time: number(&fields, 1, text)?,
                    by: fields[2].into(),
                    what: what.into(),
                })
            }
            "blink" => {
                expect_fields(&fields, 3, "3 (blink:NAME:UNTIL)", text)?;
                if !valid_name(fields[1]) {
                    return Err(invalid("name must be 1 to 32 of [A-Za-z0-9_.-]"));
                }
                Ok(Self::Blink {
                    name: fields[1].into(),
                    until: number(&fields, 2, text)?,
                })
            }
            "halt" => {
                expect_fields(&fields, 3, "3 (halt:TIME:NAME)", text)?;
                let time = number(&fields, 1, text)?;
                if !valid_name(fields[2]) {
                    return Err(invalid("name must be 1 to 32 of [A-Za-z0-9_.-]"));
                }
                Ok(Self::Halt {
                    time,
                    by: fields[2].into(),
                })
            }
            "watch" => {
                expect_fields(&fields, 1, "1 (watch)", text)?;
                Ok(Self::Watch)
            }
            "refused" => {
                expect_fields(&fields, 4, "4 (refused:ID:NAME:COUNT)", text)?;
                let whole = |i: usize| -> Result<u64, ParseError> {
                    fields[i].parse().map_err(|_| ParseError::NotANumber {
                        field: i + 1,
                        value: fields[i].into(),
                        text: text.into(),
                    })
                };
                if !valid_name(fields[2]) {
                    return Err(invalid("name must be 1 to 32 of [A-Za-z0-9_.-]"));
                }
                Ok(Self::Refused(RefusedMsg {
                    id: whole(1)?,
                    name: fields[2].into(),
                    count: whole(3)?,
                }))
            }
            "peer" => {
                if fields.len() != 15 {
                    expect_fields(
                        &fields,
                        11,
                        "11 (peer:ID:NAME:ROLE:DRIVES:AGE:time:x:ẋ:y:ẏ) or 15 (…:OFFSET:UNCERTAINTY:RTT:PPM)",
                        text,
                    )?;
                }
                let id = fields[1].parse().map_err(|_| ParseError::NotANumber {
                    field: 2,
                    value: fields[1].into(),
                    text: text.into(),
                })?;
                if !valid_name(fields[2]) {
                    return Err(invalid("name must be 1 to 32 of [A-Za-z0-9_.-]"));
                }
                let role = Role::parse(fields[3]).ok_or_else(|| invalid("unknown role"))?;
                let drives = Drives::parse(fields[4]).ok_or_else(|| invalid("unknown drives"))?;
                let f = |i| number(&fields, i, text);
                let state = StateMsg {
                    time: f(6)?,
                    x: f(7)?,
                    dx: f(8)?,
                    y: f(9)?,
                    dy: f(10)?,
                };
                let clock = if fields.len() == 15 {
                    Some(clock_report(&fields, 11, text)?)
                } else {
                    None
                };
                Ok(Self::Peer(Box::new(PeerMsg {
                    id,
                    name: fields[2].into(),
                    role,
                    drives,
                    age_s: f(5)?,
                    state,
                    clock,
                })))
            }
            "ok" => {
                expect_fields(&fields, 2, "2 (ok:WHAT)", text)?;
                Ok(Self::Ok { what: fields[1].into() })
            }
            "error" => {
                expect_fields(&fields, 3, "3 (error:CODE:TEXT)", text)?;
                let code = ErrorCode::parse(fields[1]).ok_or_else(|| invalid("unknown error code"))?;
                Ok(Self::Error {
                    code,
                    text: fields[2].into(),
                })
            }
            "cycle" => {
                if fields.len() != 5 {
                    expect_fields(&fields, 4, "4 or 5 (cycle:TIME:K:PHI[:OMEGA])", text)?;
                }
                let omega = match fields.get(4) {
                    Some(_) => {
                        let w = number(&fields, 4, text)?;
                        if !(w > 0.0 && w <= crate::sync::plausible::MAX_OMEGA) {
                            return Err(invalid("the cycle's speed must be positive and plausible"));
                        }
                        Some(w)
                    }
                    None => None,
                };
                let k: i64 = fields[2]
                    .parse()
                    .map_err(|_| invalid("the cycle index must be an integer"))?;
                let phi = number(&fields, 3, text)?;
                if !(0.0..std::f64::consts::TAU).contains(&phi) {
                    return Err(invalid("the cycle's phase must be in [0, 2π)"));
                }
                Ok(Self::Cycle(CycleMsg {
                    time: number(&fields, 1, text)?,
                    cycle: k,
                    phase: phi,
                    omega,
                }))
            }
            "ping" => {
                expect_fields(&fields, 2, "2 (ping:T)", text)?;
                Ok(Self::Ping {
                    t: number(&fields, 1, text)?,
                })
            }
            "pong" => {
                expect_fields(&fields, 3, "3 (pong:T:S)", text)?;
                Ok(Self::Pong {
                    t: number(&fields, 1, text)?,
                    server_t: number(&fields, 2, text)?,
                })
            }
            "uping" => {
                expect_fields(&fields, 3, "3 (uping:TOKEN:T)", text)?;
                Ok(Self::DatagramPing {
                    token: token(fields[1])?,
                    t: number(&fields, 2, text)?,
                })
            }
            "upong" => {
                expect_fields(&fields, 4, "4 (upong:TOKEN:T:S)", text)?;
                Ok(Self::DatagramPong {
                    token: token(fields[1])?,
                    t: number(&fields, 2, text)?,
                    server_t: number(&fields, 3, text)?,
                })
            }
            "udp" => {
                expect_fields(&fields, 2, "2 (udp:TOKEN)", text)?;
                Ok(Self::Udp {
                    token: token(fields[1])?,
                })
            }
            "multicast" if fields.len() == 1 => Ok(Self::JoinGroup),
            "multicast" => {
                expect_fields(&fields, 4, "1 (multicast) or 4 (multicast:GROUP:PORT:ID)", text)?;
                let ip: std::net::Ipv4Addr = fields[1]
                    .parse()
                    .map_err(|_| invalid("a multicast group is an IPv4 address"))?;
                if !ip.is_multicast() {
                    return Err(invalid("a multicast group is in 224.0.0.0/4"));
                }
                let port: u16 = fields[2]
                    .parse()
                    .ok()
                    .filter(|&p| p != 0)
                    .ok_or_else(|| invalid("a multicast port is 1 to 65535"))?;
                Ok(Self::Group {
                    group: std::net::SocketAddrV4::new(ip, port),
                    id: token(fields[3])?,
                })
            }
            "unicast" => {
                expect_fields(&fields, 1, "1 (unicast)", text)?;
                Ok(Self::LeaveGroup)
            }
            "dgram" => {
                expect_fields(&fields, 2, "2 (dgram:TOKEN)", text)?;
                Ok(Self::Envelope {
                    token: token(fields[1])?,
                })
            }
            "clock" => {
                expect_fields(&fields, 5, "5 (clock:OFFSET:UNCERTAINTY:RTT:PPM)", text)?;
                Ok(Self::Clock(clock_report(&fields, 1, text)?))
            }
            "challenge" | "auth" => {
                expect_fields(&fields, 2, "2 (challenge:NONCE or auth:PROOF)", text)?;
                if !super::auth::valid_hex(fields[1]) {
                    return Err(invalid("a nonce or proof is 2 to 128 lowercase hex characters"));
                }
                let value = fields[1].to_string();
                Ok(if head == "auth" {
                    Self::Auth { proof: value }
                } else {
                    Self::Challenge { nonce: value }
                })
            }
            _ => Err(invalid("unknown message word")),
        }
    }

    /// Appends the message, terminator included, to `out`.
    pub fn write_to(&self, out: &mut String) {
        // Writing into a String cannot fail.
        let _ = write!(out, "{self}");
    }

    /// The message as bytes on the wire, terminator included.
    pub fn to_wire(&self) -> String {
        self.to_string()
    }
}

/// A number as the protocol writes it: the shortest text that reads back
/// as the same `f64`, in plain decimal (`0.8`, `0.004`, `1765670400.125`)
/// unless that runs past 24 characters and the exponent form is shorter
/// (`1e-300` rather than 300 zeros).
pub(crate) struct Num(pub(crate) f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let plain = format!("{}", self.0);
        let exp = format!("{:e}", self.0);
        f.write_str(if plain.len() > 24 && exp.len() < plain.len() {
            &exp
        } else {
            &plain
        })
    }
}

impl fmt::Display for Message {
    /// Numbers are written by [`Num`], so `parse(format(m)) == m` exactly.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::State(s) => write!(
                f,
                "{}:{}:{}:{}:{};",
                Num(s.time),
                Num(s.x),
                Num(s.dx),
                Num(s.y),
                Num(s.dy)
            ),
            Self::Mean(m) => {
                write!(
                    f,
                    "{}:{}:{}:{}:{}:{}:{};",
                    Num(m.time),
                    Num(m.mx),
                    Num(m.dmx),
                    Num(m.my),
                    Num(m.dmy),
                    m.n,
                    Num(m.kappa)
                )
            }
            Self::Hello { name, role, drives } => {
                write!(f, "hello:{name}:{}:{};", role.as_str(), drives.as_str())
            }
            Self::SetKappa { token, kappa } => write!(f, "kappa:{token}:{};", Num(*kappa)),
            Self::Stop { token } => write!(f, "stop:{token};"),
            Self::EStop { token } => write!(f, "estop:{token};"),
            Self::Release { token } => write!(f, "release:{token};"),
            Self::Halt { time, by } => write!(f, "halt:{}:{by};", Num(*time)),
            Self::Telemetry { id, body } => {
                let opt = |v: Option<f64>| v.map_or("-".to_string(), |x| Num(x).to_string());
                f.write_str("telemetry:")?;
                if let Some(id) = id {
                    write!(f, "{id}:")?;
                }
                let (c, j) = match &body.hottest {
                    Some((c, j)) => (Num(*c).to_string(), j.as_str()),
                    None => ("-".to_string(), "-"),
                };
                write!(
                    f,
                    "{}:{c}:{j}:{}:{}:{};",
                    opt(body.battery),
                    opt(body.stiffness),
                    body.posture.as_str(),
                    if body.link_up { "up" } else { "down" }
                )
            }
            Self::Identify { token, name } => write!(f, "identify:{token}:{name};"),
            Self::Blink { name, until } => write!(f, "blink:{name}:{};", Num(*until)),
            Self::Commanded { time, by, what } => write!(f, "commanded:{}:{by}:{what};", Num(*time)),
            Self::Cue { token, cue } => match cue {
                Cue::Arm => write!(f, "cue:{token}:arm;"),
                Cue::Start(t) => write!(f, "cue:{token}:start:{};", Num(*t)),
                Cue::End => write!(f, "cue:{token}:end;"),
            },
            Self::Show(cue) => match cue {
                ShowCue::Armed(t) => write!(f, "show:armed:{};", Num(*t)),
                ShowCue::Start { time, cycle } => write!(f, "show:start:{}:{cycle};", Num(*time)),
                ShowCue::Ended(t) => write!(f, "show:ended:{};", Num(*t)),
            },
            Self::Watch => f.write_str("watch;"),
            Self::Refused(r) => write!(f, "refused:{}:{}:{};", r.id, r.name, r.count),
            Self::Peer(p) => {
                let s = &p.state;
                write!(
                    f,
                    "peer:{}:{}:{}:{}:{}:{}:{}:{}:{}:{}",
                    p.id,
                    p.name,
                    p.role.as_str(),
                    p.drives.as_str(),
                    Num(p.age_s),
                    Num(s.time),
                    Num(s.x),
                    Num(s.dx),
                    Num(s.y),
                    Num(s.dy)
                )?;
                if let Some(c) = &p.clock {
                    write!(
                        f,
                        ":{}:{}:{}:{}",
                        Num(c.offset_s),
                        Num(c.uncertainty_s),
                        Num(c.round_trip_s),
                        Num(c.drift_ppm)
                    )?;
                }
                f.write_str(";")
            }
            Self::Ok { what } => write!(f, "ok:{what};"),
            // Made safe, not cut: a parsed error formats back to itself.
            Self::Error { code, text } => {
                write!(f, "error:{}:{};", code.as_str(), field_safe(text).collect::<String>())
            }
            Self::Cycle(c) => match c.omega {
                Some(w) => write!(f, "cycle:{}:{}:{}:{};", Num(c.time), c.cycle, Num(c.phase), Num(w)),
                None => write!(f, "cycle:{}:{}:{};", Num(c.time), c.cycle, Num(c.phase)),
            },
            Self::Ping { t } => write!(f, "ping:{};", Num(*t)),
            Self::Pong { t, server_t } => write!(f, "pong:{}:{};", Num(*t), Num(*server_t)),
            Self::DatagramPing { token, t } => write!(f, "uping:{token}:{};", Num(*t)),
            Self::DatagramPong { token, t, server_t } => {
                write!(f, "upong:{token}:{}:{};", Num(*t), Num(*server_t))
            }
            Self::Udp { token } => write!(f, "udp:{token};"),
            Self::Envelope { token } => write!(f, "dgram:{token};"),
            Self::JoinGroup => f.write_str("multicast;"),
            Self::Group { group, id } => write!(f, "multicast:{}:{}:{id};", group.ip(), group.port()),
            Self::LeaveGroup => f.write_str("unicast;"),
            Self::Clock(c) => write!(
                f,
                "clock:{}:{}:{}:{};",
                Num(c.offset_s),
                Num(c.uncertainty_s),
                Num(c.round_trip_s),
                Num(c.drift_ppm)
            ),
            Self::Challenge { nonce } => write!(f, "challenge:{nonce};"),
            Self::Auth { proof } => write!(f, "auth:{proof};"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<Message, ParseError> {
        Message::parse(s.as_bytes())
    }

    #[test]
    fn a_cycle_report_just_under_two_pi_goes_through_and_cycle_at_rounds_to_the_cycle() {
        let c = CycleMsg {
            time: 1_765_670_400.0,
            cycle: 41,
            phase: CycleMsg::MAX_PHASE,
            omega: None,
        };
        assert_eq!(
            parse(Message::Cycle(c).to_wire().trim_end_matches(';')),
            Ok(Message::Cycle(c))
        );
        // With the sender's speed (a leader whose tempo moves), and refused
        // where the speed is none an oscillator could have.
        let fast = CycleMsg { omega: Some(3.3), ..c };
        let wire = Message::Cycle(fast).to_wire();
        assert!(wire.ends_with(":3.3;"), "{wire}");
        assert_eq!(
            parse(Message::Cycle(fast).to_wire().trim_end_matches(';')),
            Ok(Message::Cycle(fast))
        );
        for bad in [
            "cycle:5:1:0.5:0",
            "cycle:5:1:0.5:-1",
            "cycle:5:1:0.5:1e9",
            "cycle:5:1:0.5:x",
        ] {
            assert!(parse(bad).is_err(), "{bad} was taken");
        }
        // A robot a hair past the wrap, 0.01 s later at T = 2 s, is in cycle 42.
        assert_eq!(c.cycle_at(c.time + 0.01, 0.02, 2.0), Some(42));
        // One still just before it is in 41.
        assert_eq!(c.cycle_at(c.time, 6.25, 2.0), Some(41));
    }

    /// However an operator command or a proof is malformed, the error that
    /// is logged and sent back never holds the token or the proof.
    #[test]
    fn errors_never_show_a_token_or_a_proof() {
        for bad in [
            "kappa:s3cr3t-tok:abc",
            "kappa:s3cr3t-tok:-1",
            "kappa:s3cr3t-tok",
            "kappa:s3cr3t-tok:1:2",
            "stop:s3cr3t-tok:now",
            "stop:s3cr3t-tok\u{7f}",
            "auth:s3cr3t0123",
        ] {
            let e = Message::parse(bad.as_bytes()).expect_err(bad);
            let shown = format!("{e} {:?}", e.reply());
            assert!(!shown.contains("s3cr3t"), "{bad}: {shown}");
            assert!(shown.contains("<hidden>"), "{bad}: {shown}");
        }
        // Other messages are shown as they came.
        let e = parse("cycle:1:x:0.5").expect_err("cycle");
        assert!(e.to_string().contains("cycle:1:x:0.5"), "{e}");
    }

    /// The widest line a server can write, a peer line with the longest
    /// name and every number as wide as the protocol writes one, is longer
    /// than what the server reads but within what a client reads, and reads
    /// back as itself.
    #[test]
    fn the_widest_peer_line_reaches_a_client_whole() {
        let wide = -1.234_567_890_123_456_7e-300;
        let state = StateMsg {
            time: wide,
            x: wide,
            dx: wide,
            y: wide,
            dy: wide,
        };
        let peer = Message::Peer(Box::new(PeerMsg {
            id: u64::MAX,
            name: "n".repeat(MAX_NAME_LEN),
            role: Role::Observer,
            drives: Drives::Trace,
            age_s: wide,
            state,
            clock: Some(ClockReport {
                offset_s: wide,
                uncertainty_s: -wide,
                round_trip_s: -wide,
                drift_ppm: wide,
            }),
        }));
        let wire = peer.to_wire();
        let body = wire.trim_end_matches(';');
        assert!(
            body.len() > MAX_MESSAGE_LEN && body.len() <= MAX_SERVER_LINE_LEN,
            "{} bytes",
            body.len()
        );
        assert_eq!(Message::parse_within(body.as_bytes(), MAX_SERVER_LINE_LEN), Ok(peer));
        let mut got = Vec::new();
        crate::protocol::Framer::from_server().push(wire.as_bytes(), |f| got.push(f));
        assert!(
            matches!(got.as_slice(), [crate::protocol::Frame::Message(Message::Peer(_))]),
            "{got:?}"
        );
        // The server still refuses it from a client.
        assert!(matches!(parse(body), Err(ParseError::TooLong { .. })));
    }

    #[test]
    fn paper_messages_byte_exact() {
        for text in [
            "1765670400.125:0.8:-1.7:0.6:2.5;",
            "1765670400.14:0.79:-1.71:0.61:2.49:8:1;",
        ] {
            let m = parse(&text[..text.len() - 1]).expect("parses");
            assert_eq!(m.to_wire(), text);
        }
        assert!(matches!(parse("1:2:3:4:5"), Ok(Message::State(s)) if s.dy == 5.0));
        assert!(matches!(parse("1:2:3:4:5:6:7"), Ok(Message::Mean(m)) if m.n == 6 && m.kappa == 7.0));
    }

    #[test]
    fn values_round_trip_exactly() {
        let s = StateMsg {
            time: 1765670400.1234567,
            x: 0.1 + 0.2,
            dx: -1e-300,
            y: std::f64::consts::PI,
            dy: 12345.678,
        };
        let wire = Message::State(s).to_wire();
        assert_eq!(parse(&wire[..wire.len() - 1]), Ok(Message::State(s)));
    }

    #[test]
    fn rejections_are_typed_and_carry_the_text() {
        assert!(matches!(
            parse("1:nan:3:4:5"),
            Err(ParseError::NonFinite { field: 2, .. })
        ));
        assert!(matches!(
            parse("1:2:inf:4:5"),
            Err(ParseError::NonFinite { field: 3, .. })
        ));
        assert!(matches!(
            parse("1:2:3:4:1e999"),
            Err(ParseError::NonFinite { field: 5, .. })
        ));
        assert!(matches!(parse("1:2:3:4"), Err(ParseError::FieldCount { found: 4, .. })));
        assert!(matches!(
            parse("1:2:3:4:5:6.5:7"),
            Err(ParseError::NotANumber { field: 6, .. })
        ));
        assert!(matches!(
            parse("1:2:x:4:5"),
            Err(ParseError::NotANumber { field: 3, .. })
        ));
        assert!(matches!(parse("hello:a b:robot:sim"), Err(ParseError::Invalid { .. })));
        assert!(matches!(parse("hello:a:king:sim"), Err(ParseError::Invalid { .. })));
        assert!(matches!(parse("kappa:t:-1"), Err(ParseError::Invalid { .. })));
        assert!(matches!(parse("frobnicate"), Err(ParseError::Invalid { .. })));
        assert!(matches!(
            Message::parse(b"1:\xff:3:4:5"),
            Err(ParseError::NotAscii { .. })
        ));
        let long = "1".repeat(MAX_MESSAGE_LEN + 1);
        assert!(matches!(parse(&long), Err(ParseError::TooLong { .. })));
        let e = parse("1:2:zz:4:5").expect_err("rejected");
        assert!(e.to_string().contains("zz"), "{e}");
        // The reply is itself a valid message.
        let reply = e.reply().to_wire();
        assert!(matches!(
            parse(&reply[..reply.len() - 1]),
            Ok(Message::Error {
                code: ErrorCode::Malformed,
                ..
            })
        ));
    }
}
