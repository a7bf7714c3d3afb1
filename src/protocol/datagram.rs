//! Clock pings as UDP datagrams beside the connection (pure).
//!
//! On the connection a ping waits behind every late state ahead of it, so
//! its legs say more about the queue than about the network's floor, and
//! the offset estimate pays for it (`sync::clock_offset::PingPath`). A
//! `uping:TOKEN:T;` datagram to the server's port (the same number as its
//! TCP port) is answered at once with `upong:TOKEN:T:S;` to where it came
//! from; each is lost or late on its own.
//!
//! The server keeps nothing for it but each address's budget
//! ([`SourceLimit`]): it answers any well-formed uping with
//! a token of at least [`MIN_TOKEN_LEN`] characters (it says only what its
//! clock reads). The answer is the question's own bytes, `u` for `u`, with
//! the server's time added: at most [`MAX_ANSWER_GROWTH`] bytes more than a
//! question of at least 41, so a forged source gains a reflector of at
//! most 1.7 times the payload (1.4 with UDP's and IP's headers), where
//! NTP's answer is as big as its question. The participant accepts a pong only
//! from the server's address (its socket is connected), only with its own
//! token (16 random bytes, new for each connection), and only for a ping it
//! sent and has not yet heard back: a stranger who cannot see its traffic
//! cannot slip it a sample, and one sample is what a floor estimate would
//! follow.

use std::collections::{HashMap, VecDeque};
use std::net::IpAddr;

use super::Message;
use crate::sync::clock_offset::PingSample;

/// The most bytes a uping or an upong takes (a 32-character token and two
/// 24-character numbers, with room to spare): larger datagrams are not
/// read.
pub const MAX_DATAGRAM_LEN: usize = 256;

/// Pings still waiting for their pong are forgotten after this long (a
/// pong later than that is too old to count).
pub const PONG_WAIT_S: f64 = 10.0;

/// The shortest token the server answers (16 random bytes in hex): the
/// question is then no shorter than 41 bytes.
pub const MIN_TOKEN_LEN: usize = 32;

/// The most bytes an answer adds to its question (`:` and the server's
/// time, `;` kept).
pub const MAX_ANSWER_GROWTH: usize = 25;

/// Pings a participant waits on at most (500 at fifty a second over
/// `PONG_WAIT_S`; a wall clock stepped back must not grow the list).
const MAX_WAITING: usize = 1000;

/// The server's answer to a datagram `bytes` at its time `now`, as bytes to
/// send back; `None` for anything but one well-formed uping with a token
/// of at least [`MIN_TOKEN_LEN`] characters. The question's fields come
/// back as they were sent.
pub fn answer(bytes: &[u8], now: f64) -> Option<Vec<u8>> {
    match parse(bytes)? {
        Message::DatagramPing { token, .. } if token.len() >= MIN_TOKEN_LEN => {
            let fields = bytes.strip_prefix(b"uping")?.strip_suffix(b";")?;
            let mut out = Vec::with_capacity(bytes.len() + MAX_ANSWER_GROWTH);
            out.extend_from_slice(b"upong");
            out.extend_from_slice(fields);
            out.push(b':');
            out.extend_from_slice(super::message::Num(now).to_string().as_bytes());
            out.push(b';');
            (out.len() <= bytes.len() + MAX_ANSWER_GROWTH).then_some(out)
        }
        _ => None,
    }
}

/// Datagrams a second the server takes from one address at most (an agent
/// sends a hundred, fifty pings and fifty states: forty robots behind one
/// address), with a burst of a fifth of a second's worth. Loopback is not
/// counted: the robots a machine runs for itself (the studio's, a lab's)
/// share its one address.
pub const DATAGRAMS_PER_SOURCE_PER_S: f64 = 4000.0;

/// Addresses the server keeps a budget for at once; past that, one idle
/// for a second makes room, and a new one is refused until there is some.
pub const MAX_SOURCES: usize = 4096;

/// The server's budget of answers for each source address (a token
/// bucket), so that a flood from one address, forged or not, costs it no
/// more than a few robots' worth, and every other address is answered as
/// before.
#[derive(Debug, Default)]
pub struct SourceLimit {
    buckets: HashMap<IpAddr, (f64, f64)>,
    /// When the table was last swept for idle addresses.
    swept_at: f64,
    /// Datagrams refused for the budget.
    pub refused: u64,
}

impl SourceLimit {
    /// Whether a datagram from `from` at time `now` (s) may be answered.
    pub fn allow(&mut self, from: IpAddr, now: f64) -> bool {
        // An IPv4 address mapped into IPv6 (a dual-stack socket) as itself.
        let from = from.to_canonical();
        if from.is_loopback() {
            return true;
        }
        let burst = DATAGRAMS_PER_SOURCE_PER_S / 5.0;
        if !self.buckets.contains_key(&from) && self.buckets.len() >= MAX_SOURCES {
            // A sweep reads the whole table: at most ten a second, so that
            // a flood from forged addresses costs a lookup each.
            if (now - self.swept_at).abs() >= 0.1 {
                self.swept_at = now;
                self.buckets.retain(|_, (_, at)| now - *at < 1.0);
            }
            if self.buckets.len() >= MAX_SOURCES {
                self.refused += 1;
                return false;
            }
        }
        let (tokens, at) = self.buckets.entry(from).or_insert((burst, now));
        *tokens = (*tokens + (now - *at).max(0.0) * DATAGRAMS_PER_SOURCE_PER_S).min(burst);
        *at = now;
        if *tokens >= 1.0 {
            *tokens -= 1.0;
            true
        } else {
            self.refused += 1;
            false
        }
    }
}

/// The most bytes an envelope (a datagram of messages) takes: under the
/// 1 280 bytes every IPv6 path carries whole, headers included. A state
/// and a cycle take about 150; the mean and what rides with it (the cycle,
/// a latched stop, the show, a blink) under 600.
pub const MAX_ENVELOPE_LEN: usize = 1200;

/// Whether a participant may send `m` in an envelope: its state and its
/// cycle, the messages of every tick. Everything else (its hello, its
/// proof, the operator's commands) goes on the connection, whose order and
/// admission it needs.
pub fn travels_by_datagram(m: &Message) -> bool {
    matches!(m, Message::State(_) | Message::Cycle(_))
}

/// Appends to `out` the envelope for the connection that holds `token`:
/// `dgram:TOKEN;` and then `body`, its messages as they go on a connection.
pub fn seal(token: &str, body: &[u8], out: &mut Vec<u8>) {
    out.extend_from_slice(b"dgram:");
    out.extend_from_slice(token.as_bytes());
    out.push(b';');
    out.extend_from_slice(body);
}

/// An envelope's token and the messages after it, for the caller's framer;
/// `None` for anything but a datagram of at most [`MAX_ENVELOPE_LEN`]
/// bytes that begins with `dgram:TOKEN;`, TOKEN hex of at least
/// [`MIN_TOKEN_LEN`] characters.
pub fn open(bytes: &[u8]) -> Option<(&str, &[u8])> {
    if bytes.len() > MAX_ENVELOPE_LEN {
        return None;
    }
    let rest = bytes.strip_prefix(b"dgram:")?;
    let end = rest.iter().position(|&b| b == b';')?;
    let token = std::str::from_utf8(&rest[..end]).ok()?;
    (token.len() >= MIN_TOKEN_LEN && super::auth::valid_hex(token)).then_some((token, &rest[end + 1..]))
}

/// Each message of an envelope's `body` (from [`open`]), in order, parsed
/// as a connection's framer of at most `max_len` bytes a message would:
/// every one ends with its `;` (bytes after the last are not a message and
/// are dropped) and may be padded with blanks.
pub fn each_message(body: &[u8], max_len: usize, mut sink: impl FnMut(Result<Message, super::ParseError>)) {
    let mut rest = body;
    while let Some(end) = rest.iter().position(|&b| b == b';') {
        let message = rest[..end].trim_ascii();
        rest = &rest[end + 1..];
        if !message.is_empty() {
            sink(Message::parse_within(message, max_len));
        }
    }
}

/// One message alone in a datagram, its `;` included.
fn parse(bytes: &[u8]) -> Option<Message> {
    if bytes.len() > MAX_DATAGRAM_LEN {
        return None;
    }
    let body = bytes.strip_suffix(b";")?;
    Message::parse(body).ok()
}

/// A participant's side: its token, and the pings it is waiting to hear
/// back.
#[derive(Debug, Clone)]
pub struct PingLedger {
    token: String,
    waiting: VecDeque<f64>,
    /// How many pongs came back and counted.
    pub answered: u64,
    /// How many datagrams were refused (not a pong, another token, a ping
    /// never sent or already answered).
    pub refused: u64,
}

impl PingLedger {
    /// A ledger for one connection, with `token` (hex, from
    /// `auth::fresh_nonce`).
    pub fn new(token: String) -> Self {
        Self {
            token,
            waiting: VecDeque::new(),
            answered: 0,
            refused: 0,
        }
    }

    /// The token its pings (and the connection's other datagrams) carry.
    pub fn token(&self) -> &str {
        &self.token
    }

    /// The uping to send at local time `t`, as bytes.
    pub fn ping(&mut self, t: f64) -> String {
        while self
            .waiting
            .front()
            .is_some_and(|&w| w < t - PONG_WAIT_S || self.waiting.len() >= MAX_WAITING)
        {
            self.waiting.pop_front();
        }
        self.waiting.push_back(t);
        Message::DatagramPing {
            token: self.token.clone(),
            t,
        }
        .to_wire()
    }

    /// The sample a datagram `bytes` received at local time `received`
    /// gives, or `None` (and counted as refused) if it is not the pong of a
    /// ping of ours still waiting.
    pub fn accept(&mut self, bytes: &[u8], received: f64) -> Option<PingSample> {
        let sample = match parse(bytes) {
            Some(Message::DatagramPong { token, t, server_t }) if token == self.token => {
                // Exactly a time we sent (the number reads back bit for bit).
                self.waiting.iter().position(|&w| w == t).map(|i| {
                    self.waiting.remove(i);
                    PingSample {
                        sent: t,
                        server: server_t,
                        received,
                    }
                })
            }
            _ => None,
        };
        match sample {
            Some(_) => self.answered += 1,
            None => self.refused += 1,
        }
        sample
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_uping_is_answered_with_its_token_and_time_and_nothing_else_is() {
        let token = "0a1b".repeat(8);
        let ask = format!("uping:{token}:1765670400.125;");
        let reply = answer(ask.as_bytes(), 1765670401.5).expect("an answer");
        assert_eq!(reply, format!("upong:{token}:1765670400.125:1765670401.5;").as_bytes());
        // The time comes back as it was written, not as it would be
        // formatted (which could be longer: a reflector grows no answer).
        let terse = format!("uping:{token}:1e9;");
        let reply = answer(terse.as_bytes(), 1e300).expect("an answer");
        assert!(reply.starts_with(format!("upong:{token}:1e9:").as_bytes()));
        assert!(
            reply.len() <= terse.len() + MAX_ANSWER_GROWTH,
            "{}",
            String::from_utf8_lossy(&reply)
        );
        // A short token is not answered.
        assert_eq!(answer(b"uping:0a1b:1765670400.125;", 1.0), None);
        for bad in [
            "ping:1765670400.125;".to_string(),
            format!("uping:{token}:1765670400.125"),
            format!("uping:{}:1;", "X".repeat(32)),
            format!("uping:{token}:nan;"),
            format!("upong:{token}:1:2;"),
            format!("uping:{token}:1;uping:{token}:2;"),
            String::new(),
        ] {
            assert_eq!(answer(bad.as_bytes(), 1.0), None, "{bad}");
        }
        let long = format!("uping:{}:1;", "ab".repeat(120));
        assert_eq!(answer(long.as_bytes(), 1.0), None);
    }

    /// A flood from one address is answered at its budget and no faster;
    /// another address meanwhile at its fifty a second, every one; the
    /// table of addresses stays bounded.
    #[test]
    fn a_flood_from_one_address_costs_only_its_own_budget() {
        let mut limit = SourceLimit::default();
        let (flood, robot): (IpAddr, IpAddr) = ([10, 0, 0, 66].into(), [10, 0, 0, 7].into());
        let (mut flooded, mut honest) = (0u32, 0u32);
        // Ten seconds: 20 000 a second from one, 50 from the other.
        for k in 0..200_000u32 {
            let now = f64::from(k) * 50e-6;
            flooded += u32::from(limit.allow(flood, now));
            if k % 400 == 0 {
                honest += u32::from(limit.allow(robot, now));
            }
        }
        let budget = DATAGRAMS_PER_SOURCE_PER_S * 10.0 + DATAGRAMS_PER_SOURCE_PER_S / 5.0;
        assert!(
            f64::from(flooded) <= budget + 1.0 && f64::from(flooded) > 0.95 * budget,
            "{flooded} answered of a budget of {budget}"
        );
        assert_eq!(honest, 500, "the honest address lost pings");
        // Forged sources by the thousand: the table stays bounded, and an
        // address already known is still answered.
        for k in 0..3 * MAX_SOURCES as u32 {
            limit.allow(IpAddr::from((k + (1 << 24)).to_be_bytes()), 10.0);
        }
        assert!(limit.buckets.len() <= MAX_SOURCES);
        assert!(limit.allow(robot, 10.5));
        // A second later the idle ones make room for a newcomer.
        assert!(limit.allow([192, 168, 1, 1].into(), 12.0));
        // The machine's own robots are never held back, nor as IPv6.
        let own: IpAddr = [127, 0, 0, 1].into();
        assert!((0..100_000).all(|_| limit.allow(own, 12.0)));
        let mapped: IpAddr = std::net::Ipv4Addr::LOCALHOST.to_ipv6_mapped().into();
        assert!((0..100_000).all(|_| limit.allow(mapped, 12.0)));
    }

    #[test]
    fn an_envelope_opens_to_its_token_and_messages_and_nothing_else_does() {
        let token = "0a1b".repeat(8);
        let state = "1765670400.5:1:0:0:3.14;cycle:1765670400.5:12:0.25;";
        let mut out = b"kept".to_vec();
        seal(&token, state.as_bytes(), &mut out);
        assert_eq!(out, format!("keptdgram:{token};{state}").as_bytes());
        out.drain(..4);
        let (got, body) = open(&out).expect("an envelope");
        assert_eq!((got, body), (token.as_str(), state.as_bytes()));
        let mut messages = Vec::new();
        each_message(body, super::super::MAX_MESSAGE_LEN, |m| messages.push(m));
        assert!(matches!(messages[..], [Ok(Message::State(_)), Ok(Message::Cycle(_))]));
        // Blanks between, a bad one among good ones, and a tail without its
        // `;` (dropped).
        let mut messages = Vec::new();
        each_message(b" 1:1:0:0:3; 1:x:0:0:3;\n1:1:0:0:3;1:1", 160, |m| messages.push(m));
        assert!(matches!(
            messages[..],
            [
                Ok(Message::State(_)),
                Err(super::super::ParseError::NotANumber { field: 2, .. }),
                Ok(Message::State(_))
            ]
        ));
        assert!(travels_by_datagram(
            &Message::parse(b"1765670400.5:1:0:0:3.14").expect("a state")
        ));
        assert!(!travels_by_datagram(&Message::Watch));
        // The envelope as a message reads back as itself.
        assert_eq!(
            Message::Envelope { token: token.clone() }.to_wire(),
            format!("dgram:{token};")
        );
        assert_eq!(
            Message::parse(format!("udp:{token}").as_bytes()),
            Ok(Message::Udp { token: token.clone() })
        );
        let long = format!("dgram:{token};{}", "1:1:0:0:3;".repeat(200));
        for bad in [
            format!("dgram:0a1b;{state}"),
            format!("dgram:{};{state}", "X".repeat(32)),
            format!("dgram:{token}"),
            format!("uping:{token}:1;"),
            format!(" dgram:{token};{state}"),
            long,
        ] {
            assert_eq!(open(bad.as_bytes()), None, "{bad}");
        }
    }

    #[test]
    fn only_our_own_waiting_pings_come_back_once() {
        let token = "00ff".repeat(8);
        let other = "00fe".repeat(8);
        let mut ledger = PingLedger::new(token.clone());
        let out = ledger.ping(100.25);
        assert_eq!(out, format!("uping:{token}:100.25;"));
        let pong = answer(out.as_bytes(), 5000.0).expect("answered");
        // Another token, a time never sent, a ping: refused.
        assert!(ledger
            .accept(format!("upong:{other}:100.25:5000;").as_bytes(), 100.5)
            .is_none());
        assert!(ledger
            .accept(format!("upong:{token}:100.26:5000;").as_bytes(), 100.5)
            .is_none());
        assert!(ledger.accept(out.as_bytes(), 100.5).is_none());
        let s = ledger.accept(&pong, 100.5).expect("ours");
        assert_eq!((s.sent, s.server, s.received), (100.25, 5000.0, 100.5));
        // The same pong again (a replay) counts no more.
        assert!(ledger.accept(&pong, 100.6).is_none());
        assert_eq!((ledger.answered, ledger.refused), (1, 4));
        // A ping waits PONG_WAIT_S at most.
        let late = answer(ledger.ping(200.0).as_bytes(), 1.0).expect("answered");
        ledger.ping(200.0 + PONG_WAIT_S + 0.5);
        assert!(ledger.accept(&late, 211.0).is_none());
        // A clock stepped back does not grow the list without end.
        for k in 0..5000 {
            ledger.ping(1000.0 - f64::from(k));
        }
        assert!(ledger.waiting.len() <= MAX_WAITING);
    }
}
