//! Clock pings as UDP datagrams beside the connection (pure).
//!
//! On the connection a ping waits behind every late state ahead of it, so
//! its legs say more about the queue than about the network's floor, and
//! the offset estimate pays for it (`sync::clock_offset::PingPath`). A
//! `uping:TOKEN:T;` datagram to the server's port (the same number as its
//! TCP port) is answered at once with `upong:TOKEN:T:S;` to where it came
//! from; each is lost or late on its own.
//!
//! The server keeps nothing for it: it answers any well-formed uping (it
//! says only what its clock reads; the answer is the question with one
//! number more, about 75 bytes for 57, so a forged source gains a
//! reflector of 1.3 times, less than NTP's own mode 3). The participant accepts a pong only
//! from the server's address (its socket is connected), only with its own
//! token (16 random bytes, new for each connection), and only for a ping it
//! sent and has not yet heard back: a stranger who cannot see its traffic
//! cannot slip it a sample, and one sample is what a floor estimate would
//! follow.

use std::collections::VecDeque;

use super::Message;
use crate::sync::clock_offset::PingSample;

/// The most bytes a uping or an upong takes (a 32-character token and two
/// 24-character numbers, with room to spare): larger datagrams are not
/// read.
pub const MAX_DATAGRAM_LEN: usize = 256;

/// Pings still waiting for their pong are forgotten after this long (a
/// pong later than that is too old to count).
pub const PONG_WAIT_S: f64 = 10.0;

/// The server's answer to a datagram `bytes` at its time `now`, as bytes to
/// send back; `None` for anything but one well-formed uping.
pub fn answer(bytes: &[u8], now: f64) -> Option<String> {
    match parse(bytes)? {
        Message::DatagramPing { token, t } => Some(
            Message::DatagramPong {
                token,
                t,
                server_t: now,
            }
            .to_wire(),
        ),
        _ => None,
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

    /// The uping to send at local time `t`, as bytes.
    pub fn ping(&mut self, t: f64) -> String {
        while self.waiting.front().is_some_and(|&w| w < t - PONG_WAIT_S) {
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
        let reply = answer(b"uping:0a1b:1765670400.125;", 1765670401.5).expect("an answer");
        assert_eq!(reply, "upong:0a1b:1765670400.125:1765670401.5;");
        for bad in [
            &b"ping:1765670400.125;"[..],
            b"uping:0a1b:1765670400.125",
            b"uping:XYZ:1;",
            b"uping:0a1b:nan;",
            b"upong:0a1b:1:2;",
            b"uping:0a1b:1;uping:0a1b:2;",
            b"",
        ] {
            assert_eq!(answer(bad, 1.0), None, "{}", String::from_utf8_lossy(bad));
        }
        let long = format!("uping:{}:1;", "ab".repeat(200));
        assert_eq!(answer(long.as_bytes(), 1.0), None);
    }

    #[test]
    fn only_our_own_waiting_pings_come_back_once() {
        let mut ledger = PingLedger::new("00ff".into());
        let out = ledger.ping(100.25);
        assert_eq!(out, "uping:00ff:100.25;");
        let pong = answer(out.as_bytes(), 5000.0).expect("answered");
        // Another token, a time never sent, a ping: refused.
        assert!(ledger.accept(b"upong:00fe:100.25:5000;", 100.5).is_none());
        assert!(ledger.accept(b"upong:00ff:100.26:5000;", 100.5).is_none());
        assert!(ledger.accept(b"uping:00ff:100.25;", 100.5).is_none());
        let s = ledger.accept(pong.as_bytes(), 100.5).expect("ours");
        assert_eq!((s.sent, s.server, s.received), (100.25, 5000.0, 100.5));
        // The same pong again (a replay) counts no more.
        assert!(ledger.accept(pong.as_bytes(), 100.6).is_none());
        assert_eq!((ledger.answered, ledger.refused), (1, 4));
        // A ping waits PONG_WAIT_S at most.
        let late = answer(ledger.ping(200.0).as_bytes(), 1.0).expect("answered");
        ledger.ping(200.0 + PONG_WAIT_S + 0.5);
        assert!(ledger.accept(late.as_bytes(), 211.0).is_none());
    }
}
