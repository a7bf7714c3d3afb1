//! The framer and the parser on any bytes, split where the input says (as
//! TCP splits a stream), with both limits: what the server reads and what a
//! client reads. Every message that parses formats back to itself, and the
//! framer's buffer stays bounded. The same bytes as a datagram: an answer
//! to a ping grows it by at most `MAX_ANSWER_GROWTH`, and an envelope opens
//! only to its own token and messages.
#![no_main]

use chorus::protocol::datagram;
use chorus::protocol::{Frame, Framer, Message, MAX_MESSAGE_LEN, MAX_SERVER_LINE_LEN};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Some(reply) = datagram::answer(data, 1_765_670_400.5) {
        assert!(reply.len() <= data.len() + datagram::MAX_ANSWER_GROWTH);
    }
    if let Some((token, body)) = datagram::open(data) {
        assert!(data.len() <= datagram::MAX_ENVELOPE_LEN && token.len() >= datagram::MIN_TOKEN_LEN);
        assert!(data.ends_with(body));
        datagram::each_message(body, MAX_MESSAGE_LEN, |_| {});
    }
    let cut = data.first().map_or(0, |&b| usize::from(b) % (data.len() + 1));
    for (mut framer, limit) in [
        (Framer::new(), MAX_MESSAGE_LEN),
        (Framer::from_server(), MAX_SERVER_LINE_LEN),
    ] {
        let mut messages = Vec::new();
        for part in [&data[..cut], &data[cut..]] {
            framer.push(part, |f| {
                if let Frame::Message(m) = f {
                    messages.push(m);
                }
            });
            assert!(framer.pending() <= limit + 1, "buffered {} bytes", framer.pending());
        }
        for m in messages {
            let wire = m.to_wire();
            let body = wire.strip_suffix(';').expect("a message ends with ;");
            let again = Message::parse_within(body.as_bytes(), MAX_SERVER_LINE_LEN)
                .unwrap_or_else(|e| panic!("{m:?} formats as `{wire}`, which does not parse: {e}"));
            assert_eq!(again, m, "`{wire}` reads back as another message");
        }
    }
});
