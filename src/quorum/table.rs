//! The server's state and its response to each message, with no I/O, so the
//! swarm simulator runs the very same aggregation as the TCP server.

use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::sync::Arc;

use crate::protocol::auth::ShowKey;
use crate::protocol::{
    ClockReport, CycleMsg, Drives, ErrorCode, MeanMsg, Message, PeerMsg, RefusedMsg, Role, StateMsg,
};
use crate::sync::clock_offset::{silence_limit, stale_limit};
use crate::sync::{group_mean, plausible, Contribution, MeanRule, Prediction, TimedState};

/// The default for [`QuorumTable::silence_s`]: a dozen send intervals at 50 Hz.
pub const DEFAULT_SILENCE_S: f64 = 0.25;

/// Messages one connection's token may bring by datagram a second at
/// most, sustained and in one burst, as many as the server reads from a
/// connection (`server::MESSAGE_BUDGET_PER_S`): an honest robot sends a
/// hundred (its states and cycles at 50 Hz). Past it they are dropped
/// unread, so a participant, admitted or not, that floods its datagrams
/// costs the server a lookup each and the others nothing.
pub const DATAGRAM_BUDGET_PER_S: f64 = 2000.0;

/// One connection's participant.
#[derive(Debug, Clone, PartialEq)]
pub struct Participant {
    /// Name from its hello, or `anon-ID` for a version-1 robot.
    pub name: String,
    /// Role from its hello; a version-1 robot is a [`Role::Robot`].
    pub role: Role,
    /// What it drives.
    pub drives: Drives,
    /// Whether it subscribed to the peer stream.
    pub watching: bool,
    /// Its latest state, if it sent one.
    pub state: Option<StateMsg>,
    /// Server clock when that state arrived.
    pub received_at: f64,
    /// Its latest cycle report.
    pub cycle: Option<CycleMsg>,
    /// Server clock of its hello (or connection): the longest-running
    /// member has the earliest.
    pub since: f64,
    /// Its clock against the server's, as it last reported it.
    pub clock: Option<ClockReport>,
    /// What it last said of its body (a real robot's telemetry).
    pub telemetry: Option<crate::protocol::Telemetry>,
    /// That, as watchers are sent it (`telemetry:ID:…;`), written once when
    /// it comes, and whether they have been sent it yet.
    telemetry_line: Option<(String, bool)>,
    /// States refused on this connection: implausible, or sent without
    /// admission.
    pub refused_states: u64,
    /// This connection's challenge, when the show has a key.
    nonce: Option<String>,
    /// Whether it may take part as its current hello says: it proved the
    /// key its role needs, or its role needs none on this server.
    pub admitted: bool,
    /// Whether it was told that it is not admitted (once per connection).
    told_unadmitted: bool,
    /// Whether it has sent one well-formed message.
    spoke: bool,
    /// Whether its hello took a name that another participant holds: until
    /// a hello with a free name, nothing it sends counts.
    name_taken: bool,
    /// The token its datagrams carry (`udp:TOKEN;`), once it said one.
    datagram_token: Option<Arc<str>>,
    /// Where its latest state came from, when it came by datagram: its
    /// means go back there (the way its states come), else on the
    /// connection.
    pub datagram_from: Option<SocketAddr>,
    /// Its budget of messages by datagram ([`DATAGRAM_BUDGET_PER_S`], a
    /// token bucket): what is left, and when it was last spent.
    datagram_budget: (f64, f64),
    /// Messages by datagram dropped past that budget.
    pub datagrams_over_budget: u64,
    /// Whether it asked for its means by the multicast group
    /// (`multicast;`): they go there while its states come by datagram.
    pub means_by_group: bool,
}

impl Participant {
    fn round_trip_s(&self) -> Option<f64> {
        self.clock.map(|c| c.round_trip_s)
    }
}

/// What the server must do after a message.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Nothing to answer.
    None,
    /// Answer this connection with a message.
    Reply(Message),
    /// Answer, then stop the server.
    Stop(Message),
}

/// Every participant and the quorum's parameters.
#[derive(Debug, Clone)]
pub struct QuorumTable {
    participants: BTreeMap<u64, Participant>,
    /// The coupling strength broadcast to every robot.
    pub kappa: f64,
    /// A state older (or newer) than this, in seconds, leaves the mean.
    pub stale_s: f64,
    /// How states are carried to the broadcast time.
    pub prediction: Prediction,
    /// A participant not heard from for this long (server clock, s) leaves
    /// the mean, however fresh its last state's timestamp: a robot that has
    /// gone quiet must not drag the group with a state extrapolated ever
    /// further. Receive gaps do not grow with latency, only with loss and
    /// jitter, so this can be much shorter than `stale_s`.
    pub silence_s: f64,
    operator_token: Option<String>,
    /// With a show key, who may take part (else the server runs open).
    pub admission: Option<Admission>,
    /// How the mean is made: outliers left out (the default) or the paper's.
    pub mean_rule: MeanRule,
    /// The operator's emergency stop, latched until released: since when
    /// (server clock) and by whom.
    halt: Option<(f64, String)>,
    /// Where the show stands, once the operator has cued it.
    show: Option<crate::protocol::ShowCue>,
    /// The robot asked to show itself, until when (server time).
    blink: Option<(String, f64)>,
    /// The latest operator command honoured: when, by whom, what.
    last_command: Option<(f64, String, String)>,
    /// Which connection each datagram token is (`udp:TOKEN;`).
    datagram_tokens: HashMap<Arc<str>, u64>,
    /// Whether the server has a UDP port for states and means (else `udp:`
    /// is refused, and everything stays on the connections).
    pub serves_datagrams: bool,
    /// The multicast group each broadcast also goes to, and the id its
    /// envelopes carry (`multicast:GROUP:PORT:ID;`); `None`: no group, and
    /// `multicast;` is answered `ok:unicast`.
    pub multicast: Option<(std::net::SocketAddrV4, Arc<str>)>,
}

/// The longest countdown a start may ask for, s.
pub const MAX_COUNTDOWN_S: f64 = 3600.0;

/// How long a robot asked to identify itself blinks, s.
pub const BLINK_S: f64 = 3.0;

/// A show with keys: each role proves the key it needs before anything it
/// sends counts.
#[derive(Debug, Clone)]
pub struct Admission {
    /// What robots, observers and operators prove; `None`: they take part
    /// without one.
    pub show_key: Option<ShowKey>,
    /// What the leader proves: the leader is never pulled and always
    /// counted, so it needs a key of its own, which no robot holds. `None`:
    /// nobody may lead this show.
    pub leader_key: Option<ShowKey>,
    /// Whether a connection without a key may watch (never send).
    pub allow_observers: bool,
}

/// What a role needs to take part.
enum Entry<'a> {
    /// Nothing: it takes part on its hello.
    Open,
    /// The proof under this key.
    Proof(&'a ShowKey),
    /// It cannot take part at all (the leader of a show without a leader key).
    Closed,
}

impl Admission {
    fn entry(&self, role: Role) -> Entry<'_> {
        let key = match role {
            Role::Leader => match &self.leader_key {
                Some(k) => Some(k),
                None => return Entry::Closed,
            },
            Role::Robot | Role::Observer | Role::Operator => self.show_key.as_ref(),
        };
        key.map_or(Entry::Open, Entry::Proof)
    }
}

impl QuorumTable {
    /// An empty quorum. Without an operator token, κ changes and stop are
    /// always refused.
    pub fn new(kappa: f64, stale_s: f64, prediction: Prediction, operator_token: Option<String>) -> Self {
        Self {
            participants: BTreeMap::new(),
            kappa,
            stale_s,
            prediction,
            silence_s: DEFAULT_SILENCE_S,
            operator_token,
            admission: None,
            mean_rule: MeanRule::default(),
            halt: None,
            show: None,
            blink: None,
            last_command: None,
            datagram_tokens: HashMap::new(),
            serves_datagrams: true,
            multicast: None,
        }
    }

    /// The latest operator command honoured, for watchers
    /// (`commanded:TIME:NAME:WHAT;`): who set κ, stopped or cued the show.
    pub fn last_command(&self) -> Option<Message> {
        self.last_command.as_ref().map(|(time, by, what)| Message::Commanded {
            time: *time,
            by: by.clone(),
            what: what.clone(),
        })
    }

    /// The robot asked to show itself, while it should (`blink:NAME:UNTIL;`
    /// to everyone who said hello, with each broadcast).
    pub fn blink(&self, now: f64) -> Option<Message> {
        self.blink
            .as_ref()
            .filter(|(_, until)| now < *until)
            .map(|(name, until)| Message::Blink {
                name: name.clone(),
                until: *until,
            })
    }

    /// The telemetry watchers have not been sent yet, as its lines
    /// (`telemetry:ID:…;`), each once: a robot says it about once a second,
    /// so a watcher has every robot's within a second of joining.
    pub fn take_telemetry(&mut self) -> String {
        let mut out = String::new();
        for p in self.participants.values_mut() {
            if let Some((line, sent)) = &mut p.telemetry_line {
                if !*sent {
                    out.push_str(line);
                    *sent = true;
                }
            }
        }
        out
    }

    /// Where the show stands, as everyone who said hello is told with each
    /// broadcast (`show:…;`) once the operator has cued it.
    pub fn show(&self) -> Option<Message> {
        self.show.map(Message::Show)
    }

    /// The group's phase speed at `now`, rad/s: the leader's (0 while its
    /// music is paused) where there is one, else the mean's, each read off
    /// its point and derivative (x·ẏ − y·ẋ)/r².
    fn group_speed(&self, now: f64) -> Option<f64> {
        let turn = |x: f64, dx: f64, y: f64, dy: f64| {
            let r2 = x * x + y * y;
            (r2 > 1e-6).then(|| (x * dy - y * dx) / r2)
        };
        let leader = self
            .participants
            .values()
            .find(|p| p.role == Role::Leader && p.state.is_some() && self.heard(p, now));
        if let Some(s) = leader.and_then(|p| p.state) {
            return turn(s.x, s.dx, s.y, s.dy);
        }
        let m = self.mean(now);
        (m.n > 0).then(|| turn(m.mx, m.dmx, m.my, m.dmy)).flatten()
    }

    /// Where a start asked for `requested` (server time) lands: at the
    /// group's first cycle start at or after it, with that cycle's index, so
    /// that every robot begins the dance's first cycle together; with the
    /// leader's music paused (it starts when told), at `requested` on the
    /// leader's cycle; with no group yet, at `requested`, cycle 0.
    pub fn start_on_a_cycle(&self, now: f64, requested: f64) -> (f64, i64) {
        let tau = std::f64::consts::TAU;
        let Some(c) = self.group_cycle(now) else {
            return (requested, 0);
        };
        // The leader's own state first: a paused leader stands, whatever
        // speed its beat map reports.
        let speed = self.group_speed(now);
        let w = if speed.is_some_and(|w| w.abs() <= 1e-3) {
            None
        } else {
            c.omega.or(speed)
        };
        match w {
            Some(w) if w > 1e-3 => {
                let turns = |t: f64| c.cycle as f64 + c.phase / tau + (t - c.time) * w / tau;
                let k = turns(requested).ceil();
                let at = c.time + (k - c.cycle as f64 - c.phase / tau) * tau / w;
                (at, k as i64)
            }
            _ => (requested, c.cycle),
        }
    }

    /// The latched emergency stop, as every connection that said hello is
    /// told with each broadcast (`halt:TIME:NAME;`): a robot that joins
    /// while it holds is stopped at once too.
    pub fn halt(&self) -> Option<Message> {
        self.halt.as_ref().map(|(time, by)| Message::Halt {
            time: *time,
            by: by.clone(),
        })
    }

    /// With keys, the challenge to open connection `id` with (its nonce is
    /// kept to check the proof); `None` on an open server.
    pub fn challenge(&mut self, id: u64, nonce: String) -> Option<Message> {
        self.admission.as_ref()?;
        let p = self.participants.get_mut(&id)?;
        p.nonce = Some(nonce.clone());
        Some(Message::Challenge { nonce })
    }

    /// Whether the broadcasts go to connection `id`: an admitted
    /// participant, or one without the key that watches where observers are
    /// allowed.
    pub fn receives(&self, id: u64) -> bool {
        self.participants.get(&id).is_some_and(|p| self.sends_to(p))
    }

    /// [`Self::receives`], for a participant in hand.
    fn sends_to(&self, p: &Participant) -> bool {
        p.admitted || (p.watching && self.admission.as_ref().is_some_and(|a| a.allow_observers))
    }

    /// A new connection with server id `id`.
    pub fn connect(&mut self, id: u64) {
        self.participants.insert(
            id,
            Participant {
                name: format!("anon-{id}"),
                role: Role::Robot,
                drives: Drives::None,
                watching: false,
                state: None,
                received_at: 0.0,
                cycle: None,
                since: f64::INFINITY,
                clock: None,
                telemetry: None,
                telemetry_line: None,
                refused_states: 0,
                nonce: None,
                // Until it says hello it is a version-1 robot.
                admitted: self.open_to(Role::Robot),
                told_unadmitted: false,
                spoke: false,
                name_taken: false,
                datagram_token: None,
                datagram_from: None,
                datagram_budget: (DATAGRAM_BUDGET_PER_S, f64::NEG_INFINITY),
                datagrams_over_budget: 0,
                means_by_group: false,
            },
        );
    }

    /// Whether connection `id` takes part by now: it spoke and is admitted
    /// (with a free name), or it watches where observers are allowed. The
    /// server closes a connection that is not engaged soon after it opens.
    pub fn engaged(&self, id: u64) -> bool {
        let allow_observers = self.admission.as_ref().is_some_and(|a| a.allow_observers);
        self.participants
            .get(&id)
            .is_some_and(|p| (p.spoke && p.admitted && !p.name_taken) || (p.watching && allow_observers))
    }

    /// Whether `role` takes part on its hello alone.
    fn open_to(&self, role: Role) -> bool {
        self.admission
            .as_ref()
            .is_none_or(|a| matches!(a.entry(role), Entry::Open))
    }

    /// A connection closed: its state leaves the mean at once.
    pub fn disconnect(&mut self, id: u64) {
        if let Some(token) = self.participants.remove(&id).and_then(|p| p.datagram_token) {
            self.datagram_tokens.remove(&token);
        }
    }

    /// Applies a message that came by datagram from `from`, in an envelope
    /// with `token`, at server time `now`: as if on that token's connection
    /// (its admission, its checks), which is returned with the action;
    /// `None` for a token no connection holds. Only states and cycles
    /// travel so (`datagram::travels_by_datagram`); a state, taken or not,
    /// sends the connection's means back to `from`.
    pub fn handle_datagram(
        &mut self,
        token: &str,
        from: SocketAddr,
        message: Message,
        now: f64,
    ) -> Option<(u64, Action)> {
        let id = *self.datagram_tokens.get(token)?;
        let p = self.participants.get_mut(&id)?;
        let (left, at) = p.datagram_budget;
        let left = (left + (now - at).max(0.0) * DATAGRAM_BUDGET_PER_S).min(DATAGRAM_BUDGET_PER_S);
        if left < 1.0 {
            p.datagram_budget = (left, now);
            p.datagrams_over_budget += 1;
            return Some((id, Action::None));
        }
        p.datagram_budget = (left - 1.0, now);
        if !crate::protocol::datagram::travels_by_datagram(&message) {
            let text = "only states and cycles travel by datagram: the rest goes on the connection".into();
            return Some((
                id,
                Action::Reply(Message::Error {
                    code: ErrorCode::Refused,
                    text,
                }),
            ));
        }
        let is_state = matches!(message, Message::State(_));
        let action = self.handle(id, message, now);
        if is_state {
            if let Some(p) = self.participants.get_mut(&id) {
                p.datagram_from = Some(from);
            }
        }
        Some((id, action))
    }

    /// Every connection whose means go by datagram to its own address,
    /// with that address and its token: its latest state came so, and the
    /// broadcasts go to it (but to the group's, where it asked for that).
    pub fn datagram_receivers(&self) -> Vec<(u64, SocketAddr, Arc<str>)> {
        self.participants
            .iter()
            .filter(|(_, p)| self.sends_to(p) && !(p.means_by_group && self.multicast.is_some()))
            .filter_map(|(&id, p)| Some((id, p.datagram_from?, p.datagram_token.clone()?)))
            .collect()
    }

    /// Every connection whose means go by the multicast group, in the
    /// order of their ids: its latest state came by datagram and it asked
    /// for the group.
    pub fn group_receivers(&self) -> Vec<u64> {
        if self.multicast.is_none() {
            return Vec::new();
        }
        self.participants
            .iter()
            .filter(|(_, p)| self.sends_to(p) && p.means_by_group && p.datagram_from.is_some())
            .map(|(&id, _)| id)
            .collect()
    }

    /// The participant on connection `id`.
    pub fn participant(&self, id: u64) -> Option<&Participant> {
        self.participants.get(&id)
    }

    /// Number of connections.
    pub fn len(&self) -> usize {
        self.participants.len()
    }

    /// No connection at all.
    pub fn is_empty(&self) -> bool {
        self.participants.is_empty()
    }

    /// Applies a message from connection `id` received at server time `now`.
    pub fn handle(&mut self, id: u64, message: Message, now: f64) -> Action {
        let allow_observers = self.admission.as_ref().is_some_and(|a| a.allow_observers);
        if let Message::Hello { name, role, .. } = &message {
            if let Some(p) = self.participants.get_mut(&id) {
                p.spoke = true;
            }
            let role = *role;
            let closed = self
                .admission
                .as_ref()
                .is_some_and(|a| matches!(a.entry(role), Entry::Closed));
            let admitted = self.open_to(role);
            // A name is one dancer's: another connection that sends states
            // under it and was heard from lately keeps it (a robot back
            // after a network cut gets it once its old connection is silent).
            let taken = matches!(role, Role::Robot | Role::Leader)
                && self.participants.iter().any(|(&other, q)| {
                    other != id
                        && q.name == *name
                        && matches!(q.role, Role::Robot | Role::Leader)
                        && q.state.is_some()
                        && self.heard(q, now)
                });
            let Some(p) = self.participants.get_mut(&id) else {
                return Action::None;
            };
            let Message::Hello { name, role, drives } = message else {
                return Action::None;
            };
            if taken {
                p.admitted = false;
                p.name_taken = true;
                p.state = None;
                p.cycle = None;
                p.told_unadmitted = true;
                return Action::Reply(Message::Error {
                    code: ErrorCode::NameInUse,
                    text: format!("the name {name} is taken by a participant still dancing; say hello with another"),
                });
            }
            p.name_taken = false;
            // A hello (re)starts the participant: a robot that fell or
            // re-initialized says hello again, and its old state leaves
            // the mean until it sends a new one.
            p.name = name;
            p.role = role;
            p.drives = drives;
            p.state = None;
            p.cycle = None;
            p.since = now;
            // A new hello needs a new proof: the proof names the hello.
            p.admitted = admitted;
            return if closed {
                Action::Reply(Message::Error {
                    code: ErrorCode::Unauthorized,
                    text: "this show has no leader key: nobody may lead it".into(),
                })
            } else {
                Action::None
            };
        }
        // One lookup for everything else (the server takes every state here).
        let Some(p) = self.participants.get_mut(&id) else {
            return Action::None;
        };
        p.spoke = true;
        // Without the key a connection may say hello, prove it, ping, and
        // (where allowed) watch: nothing it sends counts or steers.
        let open_to_all = matches!(
            message,
            Message::Hello { .. } | Message::Auth { .. } | Message::Ping { .. } | Message::Error { .. }
        ) || (message == Message::Watch && allow_observers);
        if !p.admitted && !open_to_all {
            if matches!(message, Message::State(_)) {
                p.refused_states += 1;
            }
            if std::mem::replace(&mut p.told_unadmitted, true) {
                return Action::None;
            }
            return Action::Reply(Message::Error {
                code: ErrorCode::Unauthorized,
                text: "this show needs its key: say hello, then auth with the proof for this connection's challenge"
                    .into(),
            });
        }
        let refuse = |text: &str| {
            Action::Reply(Message::Error {
                code: ErrorCode::Refused,
                text: text.into(),
            })
        };
        match message {
            Message::State(s) => {
                // Its means go the way its states come: on the connection,
                // unless `handle_datagram` says otherwise.
                p.datagram_from = None;
                if matches!(p.role, Role::Observer | Role::Operator) {
                    return refuse("an observer or operator sends no state");
                }
                let t = s.timed();
                // Stamped outside the window the mean counts: no clock
                // the server can believe (the limit grows with the round
                // trip the participant reports).
                let window = stale_limit(self.stale_s, p.round_trip_s());
                let verdict = plausible::check_state(t.pos, t.vel)
                    .map_err(|e| e.to_string())
                    .and_then(|()| {
                        if (s.time - now).abs() <= window {
                            Ok(())
                        } else {
                            Err(format!(
                                "its time is {:+.3} s from the server's clock, past the stale window of {window:.3} s",
                                s.time - now
                            ))
                        }
                    });
                if let Err(why) = verdict {
                    // Counted; told at the first and then every hundredth,
                    // so that a flood of lies is not answered by a flood.
                    p.refused_states += 1;
                    return if p.refused_states % 100 == 1 {
                        Action::Reply(Message::Error {
                            code: ErrorCode::Implausible,
                            text: format!("state refused ({} so far), {why}", p.refused_states),
                        })
                    } else {
                        Action::None
                    };
                }
                p.state = Some(s);
                p.received_at = now;
                Action::None
            }
            // Taken above.
            Message::Hello { .. } => Action::None,
            Message::Auth { proof } => {
                if p.name_taken {
                    return Action::Reply(Message::Error {
                        code: ErrorCode::NameInUse,
                        text: "say hello with a free name first".into(),
                    });
                }
                let Some(admission) = &self.admission else {
                    return Action::Reply(Message::Ok { what: "auth".into() });
                };
                let key = match admission.entry(p.role) {
                    Entry::Open => return Action::Reply(Message::Ok { what: "auth".into() }),
                    Entry::Closed => {
                        return Action::Reply(Message::Error {
                            code: ErrorCode::Unauthorized,
                            text: "this show has no leader key: nobody may lead it".into(),
                        })
                    }
                    Entry::Proof(key) => key,
                };
                let proven = p
                    .nonce
                    .as_deref()
                    .is_some_and(|nonce| key.verify(nonce, &p.name, p.role, &proof));
                if !proven {
                    let which = if p.role == Role::Leader { "leader" } else { "show" };
                    return Action::Reply(Message::Error {
                        code: ErrorCode::Unauthorized,
                        text: format!(
                            "the proof does not match this connection's challenge, its hello and the {which} key"
                        ),
                    });
                }
                p.admitted = true;
                p.told_unadmitted = false;
                Action::Reply(Message::Ok { what: "auth".into() })
            }
            Message::Watch => {
                p.watching = true;
                Action::None
            }
            Message::SetKappa { token, kappa } => {
                let by = p.name.clone();
                if !self.authorized(&token) {
                    return self.unauthorized("kappa");
                }
                // Past the range every robot ignores the mean as
                // unbelievable (`robot::core::believable`): refused here.
                if let Err(e) = crate::bounds::check("κ", kappa, crate::bounds::KAPPA, "") {
                    return refuse(&e.to_string());
                }
                self.kappa = kappa;
                self.last_command = Some((now, by, format!("kappa={}", crate::protocol::message::Num(kappa))));
                Action::Reply(Message::Ok { what: "kappa".into() })
            }
            Message::Stop { token } => {
                if !self.authorized(&token) {
                    return self.unauthorized("stop");
                }
                Action::Stop(Message::Ok { what: "stop".into() })
            }
            Message::EStop { token } => {
                let by = p.name.clone();
                if !self.authorized(&token) {
                    return self.unauthorized("estop");
                }
                // Latched once: a second stop keeps the first one's time
                // and operator.
                if self.halt.is_none() {
                    tracing::warn!(%by, "emergency stop: every robot to its safe rest");
                    self.last_command = Some((now, by.clone(), "estop".into()));
                    self.halt = Some((now, by));
                }
                Action::Reply(Message::Ok { what: "estop".into() })
            }
            Message::Release { token } => {
                let by = p.name.clone();
                if !self.authorized(&token) {
                    return self.unauthorized("release");
                }
                if self.halt.take().is_some() {
                    tracing::warn!(%by, "emergency stop released");
                    self.last_command = Some((now, by, "release".into()));
                }
                Action::Reply(Message::Ok { what: "release".into() })
            }
            Message::Cue { token, cue } => {
                let by = p.name.clone();
                if !self.authorized(&token) {
                    return self.unauthorized("cue");
                }
                use crate::protocol::{Cue, ShowCue};
                let show = match cue {
                    Cue::Arm => ShowCue::Armed(now),
                    Cue::Start(at) => {
                        // Not in the past (the dance would begin mid-way),
                        // not past an hour on.
                        let at = at.clamp(now, now + MAX_COUNTDOWN_S);
                        let (time, cycle) = self.start_on_a_cycle(now, at);
                        ShowCue::Start { time, cycle }
                    }
                    Cue::End => ShowCue::Ended(now),
                };
                tracing::info!(%by, ?show, "cued");
                let what = match show {
                    ShowCue::Armed(_) => "cue-arm",
                    ShowCue::Start { .. } => "cue-start",
                    ShowCue::Ended(_) => "cue-end",
                };
                self.last_command = Some((now, by, what.into()));
                self.show = Some(show);
                Action::Reply(Message::Ok { what: "cue".into() })
            }
            Message::Cycle(c) => {
                if matches!(p.role, Role::Observer | Role::Operator) {
                    return refuse("an observer or operator is in no cycle");
                }
                // Only the leader's speed is shared: a robot that says one
                // steers nobody (the median report is relayed without it).
                let omega = if p.role == Role::Leader { c.omega } else { None };
                p.cycle = Some(CycleMsg { omega, ..c });
                if !p.since.is_finite() {
                    p.since = now;
                }
                Action::None
            }
            Message::Ping { t } => Action::Reply(Message::Pong { t, server_t: now }),
            // Over the stream it would wait behind the states, which is what
            // the datagram is for.
            Message::DatagramPing { .. } => refuse("a uping goes to the server's UDP port, not over the connection"),
            Message::Envelope { .. } => {
                refuse("a dgram heads a datagram to the server's UDP port, not a message on the connection")
            }
            Message::Udp { token } => {
                if matches!(p.role, Role::Observer | Role::Operator) {
                    return refuse("an observer or operator sends no state");
                }
                if !self.serves_datagrams {
                    return refuse("this server has no UDP port: states and means stay on the connection");
                }
                if token.len() < crate::protocol::datagram::MIN_TOKEN_LEN {
                    return refuse("a datagram token is at least 32 hex characters");
                }
                let token: Arc<str> = token.into();
                match self.datagram_tokens.get(&token) {
                    Some(&holder) if holder == id => {}
                    Some(_) => return refuse("that datagram token is another connection's"),
                    None => {
                        if let Some(old) = p.datagram_token.replace(token.clone()) {
                            self.datagram_tokens.remove(&old);
                        }
                        p.datagram_from = None;
                        self.datagram_tokens.insert(token, id);
                    }
                }
                Action::Reply(Message::Ok { what: "udp".into() })
            }
            Message::JoinGroup => {
                if matches!(p.role, Role::Observer | Role::Operator) {
                    return refuse("an observer or operator sends no state, and gets its means on the connection");
                }
                if p.datagram_token.is_none() {
                    return refuse("say udp:TOKEN; first: the group carries the means of states that come by datagram");
                }
                match &self.multicast {
                    Some((group, id)) => {
                        p.means_by_group = true;
                        Action::Reply(Message::Group {
                            group: *group,
                            id: id.to_string(),
                        })
                    }
                    None => Action::Reply(Message::Ok { what: "unicast".into() }),
                }
            }
            Message::LeaveGroup => {
                p.means_by_group = false;
                Action::Reply(Message::Ok { what: "unicast".into() })
            }
            Message::Clock(c) => {
                p.clock = Some(c);
                Action::None
            }
            Message::Telemetry { id: None, body } => {
                if p.role != Role::Robot {
                    return refuse("only a robot reports its body");
                }
                let line = Message::Telemetry {
                    id: Some(id),
                    body: body.clone(),
                }
                .to_wire();
                p.telemetry_line = Some((line, false));
                p.telemetry = Some(*body);
                Action::None
            }
            Message::Identify { token, name } => {
                let by = p.name.clone();
                if !self.authorized(&token) {
                    return self.unauthorized("identify");
                }
                self.last_command = Some((now, by, format!("identify={name}")));
                self.blink = Some((name, now + BLINK_S));
                Action::Reply(Message::Ok {
                    what: "identify".into(),
                })
            }
            Message::Mean(_)
            | Message::Peer(_)
            | Message::Refused(_)
            | Message::Ok { .. }
            | Message::Pong { .. }
            | Message::DatagramPong { .. }
            | Message::Halt { .. }
            | Message::Show(_)
            | Message::Blink { .. }
            | Message::Commanded { .. }
            | Message::Telemetry { id: Some(_), .. }
            | Message::Group { .. }
            | Message::Challenge { .. } => refuse("the server does not take this message"),
            // An error reply from a client is only logged by the caller.
            Message::Error { .. } => Action::None,
        }
    }

    fn authorized(&self, token: &str) -> bool {
        match &self.operator_token {
            // Compare every byte so the time taken does not tell how much matched.
            Some(t) => {
                t.len() == token.len() && t.bytes().zip(token.bytes()).fold(0u8, |acc, (a, b)| acc | (a ^ b)) == 0
            }
            None => false,
        }
    }

    fn unauthorized(&self, what: &str) -> Action {
        let text = match self.operator_token {
            Some(_) => format!("{what} needs the operator token"),
            None => format!("{what} refused: the server has no operator token"),
        };
        Action::Reply(Message::Error {
            code: ErrorCode::Unauthorized,
            text,
        })
    }

    /// The group's cycle, relayed to everyone: the leader's report, else the
    /// robots' median one, among those heard from within `silence_s` of
    /// `now`. The median is by position in the dance (cycle plus the part of
    /// a turn), so no single robot, however long it has run, jumps the group
    /// elsewhere; between two middle reports the longest-running robot's
    /// (the earliest hello) is taken.
    pub fn group_cycle(&self, now: f64) -> Option<CycleMsg> {
        let heard = |p: &&Participant| p.cycle.is_some() && self.heard(p, now);
        let members = || self.participants.values().filter(heard);
        if let Some(c) = members().find(|p| p.role == Role::Leader).and_then(|p| p.cycle) {
            return Some(c);
        }
        let mut robots: Vec<(f64, f64, CycleMsg)> = members()
            .filter(|p| p.role == Role::Robot)
            .filter_map(|p| {
                p.cycle
                    .map(|c| (c.cycle as f64 + c.phase / std::f64::consts::TAU, p.since, c))
            })
            .collect();
        if robots.is_empty() {
            return None;
        }
        robots.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        let n = robots.len();
        let middle = &robots[(n - 1) / 2..=n / 2];
        middle.iter().min_by(|a, b| a.1.total_cmp(&b.1)).map(|r| r.2)
    }

    /// Whether `p` was heard from within its silence limit of `now`:
    /// `silence_s`, grown with the round trip it reports.
    fn heard(&self, p: &Participant, now: f64) -> bool {
        now - p.received_at <= silence_limit(self.silence_s, p.round_trip_s())
    }

    /// The mean at shared time `at` over the fresh states, as broadcast. A
    /// state is fresh within `stale_s` of `at`, grown with the round trip
    /// its participant reports (`sync::clock_offset::stale_limit`).
    pub fn mean(&self, at: f64) -> MeanMsg {
        let states: Vec<(TimedState, f64, bool)> = self
            .participants
            .values()
            .filter(|p| self.heard(p, at))
            .filter_map(|p| {
                let limit = stale_limit(self.stale_s, p.round_trip_s());
                Some((p.state?.timed(), limit, p.role == Role::Leader))
            })
            .collect();
        let fresh = states.iter().map(|(state, stale_s, trusted)| Contribution {
            state,
            stale_s: *stale_s,
            trusted: *trusted,
        });
        MeanMsg::from_mean(&group_mean(fresh, at, self.prediction, self.mean_rule), self.kappa)
    }

    /// The latest state of every robot and leader with an id in `ids`
    /// heard from lately (as the mean counts them), with its name.
    pub fn heard_states(&self, now: f64, ids: std::ops::Range<u64>) -> Vec<(String, StateMsg)> {
        self.participants
            .range(ids)
            .filter(|(_, p)| matches!(p.role, Role::Robot | Role::Leader) && self.heard(p, now))
            .filter_map(|(_, p)| Some((p.name.clone(), p.state?)))
            .collect()
    }

    /// Every participant that has sent a state, in id order, for observers;
    /// `now` is the server clock, for the ages.
    pub fn peers(&self, now: f64) -> Vec<PeerMsg> {
        self.participants
            .iter()
            .filter_map(|(&id, p)| {
                p.state.map(|state| PeerMsg {
                    id,
                    name: p.name.clone(),
                    role: p.role,
                    drives: p.drives,
                    age_s: (now - p.received_at).max(0.0),
                    state,
                    clock: p.clock,
                })
            })
            .collect()
    }

    /// Every connection whose states were refused (implausible, or sent
    /// without admission), in id order, for observers.
    pub fn refusals(&self) -> Vec<RefusedMsg> {
        self.participants
            .iter()
            .filter(|(_, p)| p.refused_states > 0)
            .map(|(&id, p)| RefusedMsg {
                id,
                name: p.name.clone(),
                count: p.refused_states,
            })
            .collect()
    }

    /// Whether anyone subscribed to the peer stream.
    pub fn has_watchers(&self) -> bool {
        self.participants.values().any(|p| p.watching)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> QuorumTable {
        QuorumTable::new(1.0, 1.0, Prediction::Linear, Some("secret".into()))
    }

    #[test]
    fn the_group_cycle_is_the_leaders_else_the_longest_running_robots() {
        let mut t = table();
        let hello = |name: &str, role| Message::Hello {
            name: name.into(),
            role,
            drives: Drives::Sim,
        };
        let cycle = |k| {
            Message::Cycle(CycleMsg {
                time: 10.0,
                cycle: k,
                phase: 1.0,
                omega: None,
            })
        };
        let state = Message::State(StateMsg {
            time: 10.0,
            x: 1.0,
            dx: 0.0,
            y: 0.0,
            dy: 1.0,
        });
        for id in 1..=3 {
            t.connect(id);
        }
        t.handle(1, hello("a", Role::Robot), 1.0);
        t.handle(2, hello("b", Role::Robot), 0.5);
        for (id, k) in [(1, 7), (2, 5)] {
            t.handle(id, state.clone(), 10.0);
            t.handle(id, cycle(k), 10.0);
        }
        // b said hello first: the longest-running member.
        assert_eq!(t.group_cycle(10.0).map(|c| c.cycle), Some(5));
        // b falls and says hello again: a is now the longest running.
        t.handle(2, hello("b", Role::Robot), 10.0);
        assert_eq!(t.group_cycle(10.0).map(|c| c.cycle), Some(7));
        // The leader's wins over everyone.
        t.handle(3, hello("music", Role::Leader), 10.0);
        t.handle(3, state, 10.0);
        t.handle(3, cycle(2), 10.0);
        assert_eq!(t.group_cycle(10.0).map(|c| c.cycle), Some(2));
        // Nobody heard from lately: no cycle.
        assert_eq!(t.group_cycle(20.0), None);
    }

    /// The leader's speed is relayed with its cycle; a robot's is dropped,
    /// so that no robot sets everyone's tempo.
    #[test]
    fn only_the_leader_s_speed_is_relayed() {
        let mut t = table();
        let state = Message::State(StateMsg {
            time: 10.0,
            x: 1.0,
            dx: 0.0,
            y: 0.0,
            dy: 1.0,
        });
        let fast = Message::Cycle(CycleMsg {
            time: 10.0,
            cycle: 3,
            phase: 1.0,
            omega: Some(4.0),
        });
        for (id, role) in [(1, Role::Robot), (2, Role::Leader)] {
            t.connect(id);
            t.handle(
                id,
                Message::Hello {
                    name: format!("p{id}"),
                    role,
                    drives: Drives::Sim,
                },
                1.0,
            );
            t.handle(id, state.clone(), 10.0);
        }
        t.handle(1, fast.clone(), 10.0);
        assert_eq!(t.group_cycle(10.0).map(|c| (c.cycle, c.omega)), Some((3, None)));
        t.handle(2, fast, 10.0);
        assert_eq!(t.group_cycle(10.0).map(|c| c.omega), Some(Some(4.0)));
    }

    /// One robot, the longest running of all, reports another place in the
    /// dance: the median of the others' holds, and it moves no one.
    #[test]
    fn no_single_robot_sets_the_group_s_cycle() {
        let mut t = table();
        let report = |k, phase| {
            Message::Cycle(CycleMsg {
                time: 10.0,
                cycle: k,
                phase,
                omega: None,
            })
        };
        for id in 1..=4 {
            t.connect(id);
            t.handle(id, hello(&format!("r{id}"), Role::Robot), id as f64);
            t.handle(id, state(10.0, 1.0, 0.0), 10.0);
        }
        // Robot 1 said hello first and claims cycle 40; the others are in
        // cycle 6, one of them just past the turn.
        t.handle(1, report(40, 1.0), 10.0);
        t.handle(2, report(6, 6.2), 10.0);
        t.handle(3, report(7, 0.05), 10.0);
        t.handle(4, report(6, 6.1), 10.0);
        let c = t.group_cycle(10.0).expect("a cycle");
        assert_eq!((c.cycle, c.phase), (6, 6.2), "the median report, robot 2's");
        // With two middle reports, the longer-running robot's.
        t.disconnect(3);
        assert_eq!(t.group_cycle(10.0).map(|c| c.phase), Some(6.2));
    }

    /// A second connection that says hello with the name of a robot still
    /// dancing is refused and counts not; once the first has gone silent,
    /// the name is free (a robot back after a network cut).
    #[test]
    fn a_name_in_use_is_refused_until_its_holder_goes_quiet() {
        let mut q = table();
        for id in 1..=3 {
            q.connect(id);
        }
        assert!(!q.engaged(1), "has said nothing yet");
        q.handle(1, hello("nao3", Role::Robot), 10.0);
        q.handle(1, state(10.0, 1.0, 0.0), 10.0);
        assert!(q.engaged(1));
        assert_eq!(
            code(&q.handle(2, hello("nao3", Role::Robot), 10.1)),
            Some(ErrorCode::NameInUse)
        );
        assert_eq!(
            q.handle(2, state(10.1, -1.0, 0.0), 10.1),
            Action::None,
            "refused silently"
        );
        assert_eq!(q.mean(10.1).n, 1);
        assert!(!q.engaged(2) && !q.receives(2));
        // An observer may share a name: it sends no state.
        assert_eq!(q.handle(3, hello("nao3", Role::Observer), 10.1), Action::None);
        // nao3's first connection goes quiet: the name is free.
        assert_eq!(q.handle(2, hello("nao3", Role::Robot), 11.0), Action::None);
        q.handle(2, state(11.0, 1.0, 0.0), 11.0);
        assert!(q.engaged(2));
        assert_eq!(q.mean(11.0).n, 1);
    }

    /// The leader's role needs the leader key, which robots do not hold: a
    /// robot admitted by the show key cannot lead, and a show without a
    /// leader key has no leader at all.
    #[test]
    fn only_the_leader_key_leads() {
        let show = ShowKey::new(b"the spring tour's show key").expect("key");
        let leader = ShowKey::new(b"the spring tour's leader key").expect("key");
        let mut q = keyed(false);
        q.connect(1);
        q.challenge(1, "00aa".into());
        // No leader key on the server: the hello as leader is refused.
        assert_eq!(
            code(&q.handle(1, hello("music", Role::Leader), 1.0)),
            Some(ErrorCode::Unauthorized)
        );
        let a = q.handle(
            1,
            Message::Auth {
                proof: show.prove("00aa", "music", Role::Leader),
            },
            1.0,
        );
        assert_eq!(code(&a), Some(ErrorCode::Unauthorized));
        assert!(!q.participant(1).expect("p").admitted);
        // With one: the show key's proof for the leader role is refused,
        // the leader key's admitted.
        if let Some(a) = q.admission.as_mut() {
            a.leader_key = Some(leader.clone());
        }
        q.handle(1, hello("music", Role::Leader), 1.0);
        let a = q.handle(
            1,
            Message::Auth {
                proof: show.prove("00aa", "music", Role::Leader),
            },
            1.0,
        );
        assert_eq!(code(&a), Some(ErrorCode::Unauthorized));
        let a = q.handle(
            1,
            Message::Auth {
                proof: leader.prove("00aa", "music", Role::Leader),
            },
            1.0,
        );
        assert_eq!(a, Action::Reply(Message::Ok { what: "auth".into() }));
        q.handle(1, state(1.0, 1.0, 0.0), 1.0);
        assert_eq!(q.mean(1.0).n, 1);
        // A robot does not prove the leader key with the show key's proof.
        q.connect(2);
        q.challenge(2, "00bb".into());
        q.handle(2, hello("r2", Role::Leader), 1.0);
        let a = q.handle(
            2,
            Message::Auth {
                proof: show.prove("00bb", "r2", Role::Leader),
            },
            1.0,
        );
        assert_eq!(code(&a), Some(ErrorCode::Unauthorized));
        // A leader key alone: robots join open, the leader proves its key.
        let mut q = table();
        q.admission = Some(Admission {
            show_key: None,
            leader_key: Some(leader),
            allow_observers: false,
        });
        q.connect(1);
        assert!(q.challenge(1, "00cc".into()).is_some());
        assert!(q.receives(1), "a robot needs no key here");
        q.handle(1, state(1.0, 1.0, 0.0), 1.0);
        assert_eq!(q.mean(1.0).n, 1);
        q.handle(1, hello("r1", Role::Leader), 1.0);
        assert!(!q.receives(1), "as the leader it must prove the key");
    }

    fn state(time: f64, x: f64, y: f64) -> Message {
        Message::State(StateMsg {
            time,
            x,
            dx: 0.0,
            y,
            dy: 0.0,
        })
    }

    #[test]
    fn mean_over_fresh_connected_states() {
        let mut q = table();
        for id in 1..=3 {
            q.connect(id);
        }
        q.handle(1, state(100.0, 1.0, 0.0), 100.0);
        q.handle(2, state(100.0, 0.0, 1.0), 100.0);
        q.handle(3, state(98.0, 9.0, 9.0), 100.0); // stale at 100.2
        let m = q.mean(100.2);
        assert_eq!((m.n, m.mx, m.my, m.kappa), (2, 0.5, 0.5, 1.0));
        q.disconnect(2);
        assert_eq!(q.mean(100.2).n, 1);
    }

    #[test]
    fn a_quiet_robot_and_a_restarted_one_leave_the_mean() {
        let mut q = table();
        for id in 1..=3 {
            q.connect(id);
        }
        for id in 1..=3 {
            q.handle(id, state(100.0, 1.0, 0.0), 100.0);
        }
        // Robots 1 and 2 keep sending; robot 3 goes quiet. Its last state
        // stays fresh by its timestamp (stale_s = 1) but not by silence.
        q.handle(1, state(100.2, 1.0, 0.0), 100.2);
        q.handle(2, state(100.2, 1.0, 0.0), 100.2);
        assert_eq!(q.mean(100.2).n, 3, "within the silence window");
        q.handle(1, state(100.3, 1.0, 0.0), 100.3);
        q.handle(2, state(100.3, 1.0, 0.0), 100.3);
        assert_eq!(q.mean(100.3).n, 2, "0.3 s of silence is over {DEFAULT_SILENCE_S} s");
        // Robot 1 falls and says hello again: out until its next state.
        let hello = Message::Hello {
            name: "r1".into(),
            role: Role::Robot,
            drives: Drives::Sim,
        };
        q.handle(1, hello, 100.31);
        assert_eq!(q.mean(100.31).n, 1);
        q.handle(1, state(100.32, 0.0, 1.0), 100.32);
        assert_eq!(q.mean(100.32).n, 2);
    }

    /// Over a long link, a robot's reported round trip lets its older
    /// states and longer silences count; a robot that reports none (the
    /// paper's version 1) is held to the fixed limits, and a round trip
    /// claimed absurdly long buys no more than the cap.
    #[test]
    fn the_limits_follow_each_robot_s_round_trip() {
        let mut q = table();
        for id in 1..=3 {
            q.connect(id);
        }
        let report = |rtt: f64| {
            Message::Clock(ClockReport {
                offset_s: 0.0,
                uncertainty_s: rtt / 2.0,
                round_trip_s: rtt,
                drift_ppm: 0.0,
            })
        };
        q.handle(1, report(2.0), 99.0);
        q.handle(3, report(1e6), 99.0);
        // Each state 1.5 s old, the last heard 0.6 s ago.
        for id in 1..=3 {
            q.handle(id, state(98.5, 1.0, 0.0), 99.4);
        }
        let m = q.mean(100.0);
        assert_eq!(m.n, 2, "robots 1 (2 s round trip) and 3 count, robot 2 (none) does not");
        // 11.9 s old on arrival: past the cap of 1 + 2 × 5 s for robot 3 as
        // well, so refused as it comes, counted, and told; the last state
        // each believable robot sent is what stays.
        for id in [1, 3] {
            let a = q.handle(id, state(88.0, 1.0, 0.0), 99.9);
            assert_eq!(code(&a), Some(ErrorCode::Implausible), "robot {id}");
            assert_eq!(q.participant(id).map(|p| p.refused_states), Some(1));
        }
        assert_eq!(q.mean(100.0).n, 2);
        // A robot with no round trip is held to the fixed window.
        assert_eq!(
            code(&q.handle(2, state(101.5, 1.0, 0.0), 100.0)),
            Some(ErrorCode::Implausible)
        );
        assert_eq!(q.handle(2, state(100.9, 1.0, 0.0), 100.0), Action::None);
    }

    fn keyed(allow_observers: bool) -> QuorumTable {
        let mut q = table();
        q.admission = Some(Admission {
            show_key: Some(ShowKey::new(b"the spring tour's show key").expect("key")),
            leader_key: None,
            allow_observers,
        });
        q
    }

    fn hello(name: &str, role: Role) -> Message {
        Message::Hello {
            name: name.into(),
            role,
            drives: Drives::Sim,
        }
    }

    fn code(a: &Action) -> Option<ErrorCode> {
        match a {
            Action::Reply(Message::Error { code, .. }) => Some(*code),
            _ => None,
        }
    }

    /// With a show key, nothing a connection sends counts until it proves
    /// the key for this connection's nonce and its own hello; a proof
    /// replayed on another connection, one for another role, or one made
    /// with another key is refused; a new hello needs a new proof.
    #[test]
    fn a_keyed_show_admits_only_proven_participants() {
        let key = ShowKey::new(b"the spring tour's show key").expect("key");
        let mut q = keyed(false);
        q.connect(1);
        q.connect(2);
        assert!(matches!(q.challenge(1, "00aa".into()), Some(Message::Challenge { .. })));
        q.challenge(2, "00bb".into());
        assert!(!q.receives(1), "an unadmitted connection gets no broadcast");
        // Before the proof: the state is refused (told once), and counts not.
        q.handle(1, hello("r1", Role::Robot), 10.0);
        assert_eq!(
            code(&q.handle(1, state(10.0, 1.0, 0.0), 10.0)),
            Some(ErrorCode::Unauthorized)
        );
        assert_eq!(q.handle(1, state(10.01, 1.0, 0.0), 10.01), Action::None, "told once");
        assert_eq!(q.mean(10.02).n, 0);
        assert!(matches!(
            q.handle(1, Message::Ping { t: 1.0 }, 10.0),
            Action::Reply(Message::Pong { .. })
        ));
        // The proof for connection 1, replayed on connection 2.
        let proof = key.prove("00aa", "r1", Role::Robot);
        q.handle(2, hello("r1", Role::Robot), 10.0);
        assert_eq!(
            code(&q.handle(2, Message::Auth { proof: proof.clone() }, 10.0)),
            Some(ErrorCode::Unauthorized)
        );
        // Another key's proof, and a proof for another role.
        let other = ShowKey::new(b"another show, another key").expect("key");
        let wrong = other.prove("00aa", "r1", Role::Robot);
        assert_eq!(
            code(&q.handle(1, Message::Auth { proof: wrong }, 10.0)),
            Some(ErrorCode::Unauthorized)
        );
        let as_leader = key.prove("00aa", "r1", Role::Leader);
        assert_eq!(
            code(&q.handle(1, Message::Auth { proof: as_leader }, 10.0)),
            Some(ErrorCode::Unauthorized)
        );
        // The right one.
        assert_eq!(
            q.handle(1, Message::Auth { proof: proof.clone() }, 10.0),
            Action::Reply(Message::Ok { what: "auth".into() })
        );
        assert!(q.receives(1));
        q.handle(1, state(10.1, 1.0, 0.0), 10.1);
        assert_eq!(q.mean(10.1).n, 1);
        // Promoting itself: a hello as the leader drops the admission.
        q.handle(1, hello("r1", Role::Leader), 10.2);
        assert!(!q.participant(1).expect("p").admitted);
        assert_eq!(
            code(&q.handle(1, state(10.2, 1.0, 0.0), 10.2)),
            Some(ErrorCode::Unauthorized)
        );
        assert_eq!(q.mean(10.2).n, 0);
        // Operator commands need the admission as well as the token.
        q.connect(3);
        q.challenge(3, "00cc".into());
        let k = Message::SetKappa {
            token: "secret".into(),
            kappa: 2.0,
        };
        assert_eq!(code(&q.handle(3, k, 10.0)), Some(ErrorCode::Unauthorized));
        assert_eq!(q.kappa, 1.0);
    }

    #[test]
    fn observers_without_the_key_watch_only_where_allowed() {
        for allowed in [false, true] {
            let mut q = keyed(allowed);
            q.connect(1);
            q.challenge(1, "00aa".into());
            q.handle(1, hello("probe", Role::Observer), 1.0);
            let r = q.handle(1, Message::Watch, 1.0);
            assert_eq!(code(&r) == Some(ErrorCode::Unauthorized), !allowed, "allowed {allowed}");
            assert_eq!(q.receives(1), allowed);
            // Watching is all: no state of its own counts.
            q.handle(1, state(1.0, 1.0, 0.0), 1.0);
            assert_eq!(q.mean(1.0).n, 0);
        }
        // An open server: everyone receives, as the paper's does.
        let mut q = table();
        q.connect(1);
        assert!(q.challenge(1, "00aa".into()).is_none());
        assert!(q.receives(1));
    }

    #[test]
    fn operator_commands_need_the_token() {
        let mut q = table();
        q.connect(7);
        let a = q.handle(
            7,
            Message::SetKappa {
                token: "wrong".into(),
                kappa: 3.0,
            },
            0.0,
        );
        assert!(matches!(
            a,
            Action::Reply(Message::Error {
                code: ErrorCode::Unauthorized,
                ..
            })
        ));
        assert_eq!(q.kappa, 1.0);
        assert!(matches!(
            q.handle(7, Message::Stop { token: "secre".into() }, 0.0),
            Action::Reply(_)
        ));
        q.handle(
            7,
            Message::SetKappa {
                token: "secret".into(),
                kappa: 3.0,
            },
            0.0,
        );
        assert_eq!(q.kappa, 3.0);
        // Past the range robots believe: refused, κ kept.
        let big = Message::SetKappa {
            token: "secret".into(),
            kappa: 1e30,
        };
        assert_eq!(code(&q.handle(7, big, 0.0)), Some(ErrorCode::Refused));
        assert_eq!(q.kappa, 3.0);
        assert!(matches!(
            q.handle(7, Message::Stop { token: "secret".into() }, 0.0),
            Action::Stop(_)
        ));
        let mut open = QuorumTable::new(1.0, 1.0, Prediction::Linear, None);
        open.connect(1);
        open.handle(
            1,
            Message::SetKappa {
                token: "anything".into(),
                kappa: 2.0,
            },
            0.0,
        );
        assert_eq!(open.kappa, 1.0);
    }

    #[test]
    fn a_start_lands_on_the_groups_next_cycle_and_a_paused_leader_starts_when_told() {
        use crate::protocol::{Cue, ShowCue};
        use std::f64::consts::PI;
        let mut q = table();
        q.connect(7);
        q.handle(7, hello("console", Role::Operator), 0.0);
        // No group yet: at the time asked, cycle 0.
        assert_eq!(q.start_on_a_cycle(10.0, 12.0), (12.0, 0));
        // A robot at ω = π (T = 2 s), in cycle 5 at phase π/2 at t = 10.
        q.connect(8);
        q.handle(8, hello("nao1", Role::Robot), 10.0);
        let w = PI;
        let (x, y) = ((PI / 2.0).cos(), (PI / 2.0).sin());
        // The state's derivative is the free flow: a turn at ω.
        q.handle(
            8,
            Message::State(StateMsg {
                time: 10.0,
                x,
                dx: -w * y,
                y,
                dy: w * x,
            }),
            10.0,
        );
        q.handle(
            8,
            Message::Cycle(CycleMsg {
                time: 10.0,
                cycle: 5,
                phase: PI / 2.0,
                omega: None,
            }),
            10.0,
        );
        // At 10.5 s it is at 5.5 turns: the next cycle start is cycle 6, at
        // 11.5 s; asked for 11.6 s, cycle 7 at 13.5 s.
        let (t, k) = q.start_on_a_cycle(10.0, 10.5);
        assert!((t - 11.5).abs() < 1e-9 && k == 6, "{t} {k}");
        let (t, k) = q.start_on_a_cycle(10.0, 11.6);
        assert!((t - 13.5).abs() < 1e-9 && k == 7, "{t} {k}");
        // The cue needs the token, and is told to everyone from then on.
        let start = Message::Cue {
            token: "secret".into(),
            cue: Cue::Start(10.5),
        };
        let forged = Message::Cue {
            token: "guess".into(),
            cue: Cue::Start(10.5),
        };
        assert_eq!(code(&q.handle(8, forged, 10.0)), Some(ErrorCode::Unauthorized));
        assert_eq!(q.show(), None);
        assert_eq!(
            q.handle(7, start, 10.0),
            Action::Reply(Message::Ok { what: "cue".into() })
        );
        match q.show() {
            Some(Message::Show(ShowCue::Start { time, cycle: 6 })) => assert!((time - 11.5).abs() < 1e-9),
            other => panic!("{other:?}"),
        }
        // A paused leader (its state stands still) in cycle 0: the start is
        // when asked, on the leader's cycle (its music starts then).
        q.connect(9);
        q.handle(9, hello("music", Role::Leader), 10.0);
        q.handle(
            9,
            Message::State(StateMsg {
                time: 10.0,
                x: 1.0,
                dx: 0.0,
                y: 0.0,
                dy: 0.0,
            }),
            10.0,
        );
        q.handle(
            9,
            Message::Cycle(CycleMsg {
                time: 10.0,
                cycle: 0,
                phase: 0.0,
                omega: None,
            }),
            10.0,
        );
        assert_eq!(q.start_on_a_cycle(10.0, 15.0), (15.0, 0));
        // So does one on a beat map, which reports its music's speed while
        // paused.
        q.handle(
            9,
            Message::Cycle(CycleMsg {
                time: 10.0,
                cycle: 0,
                phase: 0.0,
                omega: Some(PI),
            }),
            10.0,
        );
        assert_eq!(q.start_on_a_cycle(10.0, 15.0), (15.0, 0));
        // A start asked for in the past begins now (not mid-way).
        let past = Message::Cue {
            token: "secret".into(),
            cue: Cue::Start(-1e300),
        };
        q.handle(7, past, 10.0);
        assert_eq!(q.show(), Some(Message::Show(ShowCue::Start { time: 10.0, cycle: 0 })));
        // Nobody but the server says where the show stands.
        assert_eq!(
            code(&q.handle(8, Message::Show(ShowCue::Armed(0.0)), 10.0)),
            Some(ErrorCode::Refused)
        );
    }

    #[test]
    fn the_emergency_stop_latches_names_its_operator_and_needs_the_token() {
        let mut q = table();
        q.connect(7);
        q.handle(7, hello("console", Role::Operator), 0.0);
        q.connect(8);
        q.handle(8, hello("nao1", Role::Robot), 0.0);
        let estop = |t: &str| Message::EStop { token: t.into() };
        let release = |t: &str| Message::Release { token: t.into() };
        // A robot without the token cannot stop the show, nor release it.
        assert_eq!(code(&q.handle(8, estop("guess"), 1.0)), Some(ErrorCode::Unauthorized));
        assert_eq!(q.halt(), None);
        assert_eq!(
            q.handle(7, estop("secret"), 2.0),
            Action::Reply(Message::Ok { what: "estop".into() })
        );
        let latched = Some(Message::Halt {
            time: 2.0,
            by: "console".into(),
        });
        assert_eq!(q.halt(), latched);
        // Watchers are told who did it.
        assert_eq!(
            q.last_command(),
            Some(Message::Commanded {
                time: 2.0,
                by: "console".into(),
                what: "estop".into(),
            })
        );
        // A second stop keeps the first one's time; a wrong release holds it.
        q.handle(7, estop("secret"), 5.0);
        assert_eq!(code(&q.handle(8, release("guess"), 6.0)), Some(ErrorCode::Unauthorized));
        assert_eq!(q.halt(), latched);
        // Nobody but the server says halt.
        let forged = Message::Halt {
            time: 0.0,
            by: "nao1".into(),
        };
        assert_eq!(code(&q.handle(8, forged, 6.5)), Some(ErrorCode::Refused));
        assert_eq!(
            q.handle(7, release("secret"), 7.0),
            Action::Reply(Message::Ok { what: "release".into() })
        );
        assert_eq!(q.halt(), None);
    }

    #[test]
    fn observers_are_not_counted_and_see_peers() {
        let mut q = table();
        q.connect(1);
        q.connect(2);
        q.handle(
            1,
            Message::Hello {
                name: "nao1".into(),
                role: Role::Robot,
                drives: Drives::Nao,
            },
            0.0,
        );
        q.handle(1, state(10.0, 1.0, 0.0), 10.0);
        q.handle(
            2,
            Message::Hello {
                name: "studio".into(),
                role: Role::Observer,
                drives: Drives::None,
            },
            0.0,
        );
        let refused = q.handle(2, state(10.0, -1.0, 0.0), 10.0);
        assert!(matches!(refused, Action::Reply(Message::Error { .. })));
        q.handle(2, Message::Watch, 10.0);
        assert!(q.has_watchers());
        assert_eq!(q.mean(10.0).n, 1);
        let peers = q.peers(10.25);
        assert_eq!(peers.len(), 1);
        assert_eq!(
            (peers[0].name.as_str(), peers[0].drives, peers[0].age_s),
            ("nao1", Drives::Nao, 0.25)
        );
    }

    /// A token said on a connection makes that connection's datagrams count
    /// as if they came on it, its admission included; a state so sends its
    /// means back to where it came from, one on the connection brings them
    /// back there; a token is one connection's, and leaves with it.
    #[test]
    fn datagrams_count_for_the_connection_that_said_their_token() {
        let mut q = QuorumTable::new(1.0, 1.0, Prediction::Linear, None);
        let (a, b): (SocketAddr, SocketAddr) = (
            "10.0.0.7:4000".parse().expect("addr"),
            "10.0.0.8:4000".parse().expect("addr"),
        );
        let token = "ab12".repeat(8);
        let robot = |name: &str| Message::Hello {
            name: name.into(),
            role: Role::Robot,
            drives: Drives::Sim,
        };
        q.connect(1);
        q.connect(2);
        q.handle(1, robot("one"), 10.0);
        q.handle(2, robot("two"), 10.0);
        // Unknown until said.
        assert_eq!(q.handle_datagram(&token, a, state(10.0, 1.0, 0.0), 10.0), None);
        let said = q.handle(1, Message::Udp { token: token.clone() }, 10.0);
        assert_eq!(said, Action::Reply(Message::Ok { what: "udp".into() }));
        // Another connection cannot take it, nor can a short one be said.
        let taken = q.handle(2, Message::Udp { token: token.clone() }, 10.0);
        assert!(
            matches!(
                taken,
                Action::Reply(Message::Error {
                    code: ErrorCode::Refused,
                    ..
                })
            ),
            "{taken:?}"
        );
        let short = q.handle(2, Message::Udp { token: "ab12".into() }, 10.0);
        assert!(matches!(short, Action::Reply(Message::Error { .. })), "{short:?}");
        assert!(q.datagram_receivers().is_empty());
        // A state by datagram counts for connection 1, means back to `a`.
        assert_eq!(
            q.handle_datagram(&token, a, state(10.0, 1.0, 0.0), 10.0),
            Some((1, Action::None))
        );
        assert_eq!(q.mean(10.0).n, 1);
        let receivers = q.datagram_receivers();
        assert_eq!(receivers.len(), 1);
        assert_eq!(
            (receivers[0].0, receivers[0].1, &*receivers[0].2),
            (1, a, token.as_str())
        );
        // From a new address (a NAT that moved it), the means follow.
        q.handle_datagram(&token, b, state(10.02, 1.0, 0.0), 10.02);
        assert_eq!(q.datagram_receivers()[0].1, b);
        // Only states and cycles travel so.
        let hello = q.handle_datagram(&token, a, robot("three"), 10.03);
        assert!(
            matches!(
                hello,
                Some((
                    1,
                    Action::Reply(Message::Error {
                        code: ErrorCode::Refused,
                        ..
                    })
                ))
            ),
            "{hello:?}"
        );
        assert_eq!(q.participant(1).map(|p| p.name.as_str()), Some("one"));
        // A lie by datagram is refused as on the connection.
        let lie = q.handle_datagram(&token, a, state(10.04, 1e300, 0.0), 10.04);
        assert!(
            matches!(
                lie,
                Some((
                    1,
                    Action::Reply(Message::Error {
                        code: ErrorCode::Implausible,
                        ..
                    })
                ))
            ),
            "{lie:?}"
        );
        // A state on the connection: its means go back there.
        q.handle(1, state(10.06, 1.0, 0.0), 10.06);
        assert!(q.datagram_receivers().is_empty());
        // The token leaves with its connection, and is free again.
        q.disconnect(1);
        assert_eq!(q.handle_datagram(&token, a, state(10.1, 1.0, 0.0), 10.1), None);
        assert_eq!(
            q.handle(2, Message::Udp { token: token.clone() }, 10.1),
            Action::Reply(Message::Ok { what: "udp".into() })
        );
        // An observer sends no state, so says no token; a server without
        // the port says none is taken.
        q.connect(3);
        q.handle(
            3,
            Message::Hello {
                name: "studio".into(),
                role: Role::Observer,
                drives: Drives::None,
            },
            10.1,
        );
        assert!(matches!(
            q.handle(
                3,
                Message::Udp {
                    token: "cd34".repeat(8)
                },
                10.1
            ),
            Action::Reply(Message::Error { .. })
        ));
        q.serves_datagrams = false;
        q.connect(4);
        assert!(matches!(
            q.handle(
                4,
                Message::Udp {
                    token: "ef56".repeat(8)
                },
                10.1
            ),
            Action::Reply(Message::Error { .. })
        ));
    }

    /// `multicast;` moves a connection's means from its own address to the
    /// group, while its states come by datagram: asked before `udp:`, on a
    /// server without a group, or by an operator, it is answered so and
    /// moves nothing; `unicast;` and a state on the connection bring the
    /// means back.
    #[test]
    fn the_group_carries_the_means_of_those_who_ask_while_their_states_come_by_datagram() {
        let mut q = QuorumTable::new(1.0, 1.0, Prediction::Linear, None);
        let a: SocketAddr = "10.0.0.7:4000".parse().expect("addr");
        let token = "cd34".repeat(8);
        q.connect(1);
        q.handle(
            1,
            Message::Hello {
                name: "one".into(),
                role: Role::Robot,
                drives: Drives::Sim,
            },
            10.0,
        );
        let refused = |action: &Action| {
            matches!(
                action,
                Action::Reply(Message::Error {
                    code: ErrorCode::Refused,
                    ..
                })
            )
        };
        let before_udp = q.handle(1, Message::JoinGroup, 10.0);
        assert!(refused(&before_udp), "{before_udp:?}");
        q.handle(1, Message::Udp { token: token.clone() }, 10.0);
        // No group on this server: the means stay the robot's own.
        assert_eq!(
            q.handle(1, Message::JoinGroup, 10.0),
            Action::Reply(Message::Ok { what: "unicast".into() })
        );
        q.handle_datagram(&token, a, state(10.0, 1.0, 0.0), 10.0);
        assert_eq!(q.datagram_receivers().len(), 1);
        assert!(q.group_receivers().is_empty());
        // With one, the answer names it and the means go there instead.
        let group: std::net::SocketAddrV4 = "239.255.70.1:47001".parse().expect("group");
        q.multicast = Some((group, "ef56".repeat(8).into()));
        assert_eq!(
            q.handle(1, Message::JoinGroup, 10.01),
            Action::Reply(Message::Group {
                group,
                id: "ef56".repeat(8)
            })
        );
        assert!(q.datagram_receivers().is_empty());
        assert_eq!(q.group_receivers(), vec![1]);
        // A state on the connection: means on the connection, by neither.
        q.handle(1, state(10.02, 1.0, 0.0), 10.02);
        assert!(q.datagram_receivers().is_empty() && q.group_receivers().is_empty());
        // By datagram again: by the group again, as it asked.
        q.handle_datagram(&token, a, state(10.04, 1.0, 0.0), 10.04);
        assert_eq!(q.group_receivers(), vec![1]);
        // `unicast;`: to its own address.
        assert_eq!(
            q.handle(1, Message::LeaveGroup, 10.05),
            Action::Reply(Message::Ok { what: "unicast".into() })
        );
        assert!(q.group_receivers().is_empty());
        assert_eq!(q.datagram_receivers().len(), 1);
        // An operator gets its means on the connection.
        q.connect(2);
        q.handle(
            2,
            Message::Hello {
                name: "op".into(),
                role: Role::Operator,
                drives: Drives::None,
            },
            10.0,
        );
        assert!(refused(&q.handle(2, Message::JoinGroup, 10.06)));
        // Nobody may tell the server where a group is.
        assert!(refused(&q.handle(
            1,
            Message::Group {
                group,
                id: "ef56".repeat(8)
            },
            10.07
        )));
    }

    /// A connection's datagrams are read at its budget and no faster: ten
    /// thousand in a second cost it all but a burst and a second's worth;
    /// another connection's meanwhile count, every one.
    #[test]
    fn a_flood_of_datagrams_is_read_at_its_connection_s_budget() {
        let mut q = QuorumTable::new(1.0, 1.0, Prediction::Linear, None);
        let a: SocketAddr = "10.0.0.7:4000".parse().expect("addr");
        let (flood, honest) = ("ab12".repeat(8), "cd34".repeat(8));
        for (id, token) in [(1, &flood), (2, &honest)] {
            q.connect(id);
            q.handle(
                id,
                Message::Hello {
                    name: format!("r{id}"),
                    role: Role::Robot,
                    drives: Drives::Sim,
                },
                20.0,
            );
            q.handle(id, Message::Udp { token: token.clone() }, 20.0);
        }
        for k in 0..10_000 {
            let now = 20.0 + f64::from(k) * 1e-4;
            q.handle_datagram(&flood, a, state(now, 1.0, 0.0), now);
            if k % 200 == 0 {
                q.handle_datagram(&honest, a, state(now, 1.0, 0.0), now);
            }
        }
        let over = |id| q.participant(id).map(|p| p.datagrams_over_budget);
        let read = 10_000 - over(1).expect("r1");
        let budget = 2.0 * DATAGRAM_BUDGET_PER_S;
        assert!(
            f64::from(read as u32) <= budget + 1.0 && f64::from(read as u32) > 0.95 * budget,
            "{read} read of a budget of {budget}"
        );
        assert_eq!(over(2), Some(0));
    }

    /// On a show with a key, a token said before the proof is refused, and
    /// a datagram state of a connection not admitted does not count.
    #[test]
    fn datagrams_need_the_admission_their_connection_needs() {
        let key = ShowKey::new(b"a show key of enough length for the test").expect("a key");
        let mut q = QuorumTable::new(1.0, 1.0, Prediction::Linear, None);
        q.admission = Some(Admission {
            show_key: Some(key),
            leader_key: None,
            allow_observers: false,
        });
        q.connect(1);
        q.handle(
            1,
            Message::Hello {
                name: "one".into(),
                role: Role::Robot,
                drives: Drives::Sim,
            },
            10.0,
        );
        let token = "ab12".repeat(8);
        let said = q.handle(1, Message::Udp { token: token.clone() }, 10.0);
        assert!(
            matches!(
                said,
                Action::Reply(Message::Error {
                    code: ErrorCode::Unauthorized,
                    ..
                })
            ),
            "{said:?}"
        );
        assert_eq!(
            q.handle_datagram(
                &token,
                "10.0.0.7:4000".parse().expect("addr"),
                state(10.0, 1.0, 0.0),
                10.0
            ),
            None
        );
        assert_eq!(q.mean(10.0).n, 0);
    }
}
