//! Splitting a byte stream into messages, with a bounded buffer.
//!
//! Messages end with `;`; whitespace between them is ignored. A stream that
//! runs past [`MAX_MESSAGE_LEN`] (on a client, [`MAX_SERVER_LINE_LEN`])
//! without a terminator is reported once as too long and skipped up to the
//! next `;`, so a peer can never make the buffer grow without bound.

use super::message::{sanitize, Message, ParseError, MAX_MESSAGE_LEN, MAX_SERVER_LINE_LEN};

/// What the framer yields.
#[derive(Debug, Clone, PartialEq)]
pub enum Frame {
    /// A parsed message.
    Message(Message),
    /// A message that did not parse; the stream goes on.
    Invalid(ParseError),
}

/// Accumulates bytes and yields whole messages.
#[derive(Debug)]
pub struct Framer {
    buf: Vec<u8>,
    /// Inside an over-long message, skipping to its terminator.
    skipping: bool,
    /// The longest message taken.
    max_len: usize,
}

impl Default for Framer {
    fn default() -> Self {
        Self::new()
    }
}

impl Framer {
    /// An empty framer for what the server reads: messages of at most
    /// [`MAX_MESSAGE_LEN`] bytes.
    pub fn new() -> Self {
        Self {
            buf: Vec::new(),
            skipping: false,
            max_len: MAX_MESSAGE_LEN,
        }
    }

    /// An empty framer for what a client reads from the server: lines of at
    /// most [`MAX_SERVER_LINE_LEN`] bytes.
    pub fn from_server() -> Self {
        Self {
            max_len: MAX_SERVER_LINE_LEN,
            ..Self::new()
        }
    }

    /// Feeds received bytes and calls `sink` for each complete message, in
    /// order.
    pub fn push(&mut self, mut bytes: &[u8], mut sink: impl FnMut(Frame)) {
        while !bytes.is_empty() {
            match bytes.iter().position(|&b| b == b';') {
                Some(i) => {
                    let (body, rest) = (&bytes[..i], &bytes[i + 1..]);
                    bytes = rest;
                    if self.skipping {
                        self.skipping = false;
                        self.buf.clear();
                        continue;
                    }
                    if self.buf.len() + body.len() > self.max_len + 64 {
                        // Far too long: do not even copy it.
                        let mut start = self.buf[..self.buf.len().min(80)].to_vec();
                        start.extend_from_slice(&body[..body.len().min(80)]);
                        let len = self.buf.len() + body.len();
                        self.buf.clear();
                        sink(Frame::Invalid(too_long(len, self.max_len, &start)));
                        continue;
                    }
                    self.buf.extend_from_slice(body);
                    let message = std::mem::take(&mut self.buf);
                    let trimmed = message.trim_ascii();
                    if trimmed.is_empty() {
                        continue;
                    }
                    sink(match Message::parse_within(trimmed, self.max_len) {
                        Ok(m) => Frame::Message(m),
                        Err(e) => Frame::Invalid(e),
                    });
                }
                None => {
                    if !self.skipping {
                        self.buf.extend_from_slice(bytes);
                        // Whitespace between messages is not kept: a stream
                        // of blanks must not grow the buffer either.
                        let blanks = self.buf.len() - self.buf.trim_ascii_start().len();
                        self.buf.drain(..blanks);
                        if self.buf.len() > self.max_len {
                            let start = std::mem::take(&mut self.buf);
                            sink(Frame::Invalid(too_long(start.len(), self.max_len, &start)));
                            self.skipping = true;
                        }
                    }
                    bytes = &[];
                }
            }
        }
    }

    /// Bytes buffered of an incomplete message (a half message at hang-up).
    pub fn pending(&self) -> usize {
        self.buf.len()
    }
}

/// The error for a message of `len` bytes, past `max`, that begins with
/// `start`.
fn too_long(len: usize, max: usize, start: &[u8]) -> ParseError {
    ParseError::TooLong {
        len,
        max,
        text: sanitize(&String::from_utf8_lossy(&start[..start.len().min(80)])),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(chunks: &[&[u8]]) -> Vec<Frame> {
        let mut f = Framer::new();
        let mut out = Vec::new();
        for c in chunks {
            f.push(c, |fr| out.push(fr));
        }
        out
    }

    #[test]
    fn split_across_reads_and_whitespace() {
        let out = frames(&[b"  1:2:3", b":4:5;\n watch", b";;\r\n ping:1.5;"]);
        assert_eq!(out.len(), 3);
        assert!(matches!(out[0], Frame::Message(Message::State(_))));
        assert_eq!(out[1], Frame::Message(Message::Watch));
        assert_eq!(out[2], Frame::Message(Message::Ping { t: 1.5 }));
    }

    #[test]
    fn over_long_line_is_reported_once_and_skipped() {
        let big = vec![b'7'; 100_000];
        let out = frames(&[&big[..40_000], &big[40_000..], b";watch;"]);
        assert_eq!(out.len(), 2, "{out:?}");
        assert!(matches!(out[0], Frame::Invalid(ParseError::TooLong { .. })));
        assert_eq!(out[1], Frame::Message(Message::Watch));
        // Also when the whole thing arrives in one read with its terminator.
        let mut one = big.clone();
        one.extend_from_slice(b";watch;");
        let out = frames(&[&one]);
        assert!(matches!(out[0], Frame::Invalid(ParseError::TooLong { .. })));
        assert_eq!(out[1], Frame::Message(Message::Watch));
    }

    #[test]
    fn buffer_stays_bounded() {
        let mut f = Framer::new();
        for _ in 0..1000 {
            f.push(&[b'x'; 1000], |_| {});
            assert!(f.pending() <= MAX_MESSAGE_LEN + 1000);
        }
        // Blanks between messages (found by fuzzing: they were kept).
        let mut f = Framer::new();
        let mut out = Vec::new();
        for _ in 0..1000 {
            f.push(&[b'\n'; 1000], |fr| out.push(fr));
            assert_eq!(f.pending(), 0);
        }
        f.push(b"  watch;", |fr| out.push(fr));
        assert_eq!(out, [Frame::Message(Message::Watch)]);
    }
}
