//! The few MQTT 3.1.1 packets a load generator needs (pure): CONNECT,
//! SUBSCRIBE and QoS 0 PUBLISH out; CONNACK, SUBACK and PUBLISH in. Enough
//! to measure a broker beside the quorum server (`chorus bench server
//! --mosquitto`), not a general client: no QoS 1 or 2, no will, no
//! authentication, no keep-alive (0: the broker never expects a ping).

use thiserror::Error;

/// What a packet from the broker is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Incoming {
    /// CONNACK with its return code (0: accepted).
    ConnAck(u8),
    /// SUBACK (its packet id).
    SubAck(u16),
    /// A QoS 0 PUBLISH.
    Publish {
        /// Its topic.
        topic: String,
        /// Its payload.
        payload: Vec<u8>,
    },
    /// Any other packet type (its first byte's upper half).
    Other(u8),
}

/// A packet that cannot be read.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum MqttError {
    /// The remaining length takes more than four bytes.
    #[error("an MQTT remaining length longer than four bytes")]
    LengthTooLong,
    /// A packet larger than the reader allows.
    #[error("an MQTT packet of {0} bytes, more than the {MAX_PACKET} allowed")]
    TooLarge(usize),
    /// A PUBLISH too short for its topic, or one with QoS above 0.
    #[error("a malformed MQTT {0}")]
    Malformed(&'static str),
}

/// The largest packet read.
pub const MAX_PACKET: usize = 64 * 1024;

fn put_length(out: &mut Vec<u8>, mut n: usize) {
    loop {
        let mut byte = (n % 128) as u8;
        n /= 128;
        if n > 0 {
            byte |= 0x80;
        }
        out.push(byte);
        if n == 0 {
            break;
        }
    }
}

fn put_str(out: &mut Vec<u8>, s: &str) {
    let len = s.len().min(u16::MAX as usize);
    out.extend_from_slice(&(len as u16).to_be_bytes());
    out.extend_from_slice(&s.as_bytes()[..len]);
}

fn packet(first: u8, body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len() + 5);
    out.push(first);
    put_length(&mut out, body.len());
    out.extend_from_slice(body);
    out
}

/// CONNECT with a clean session, no keep-alive, as `client_id`.
pub fn connect(client_id: &str) -> Vec<u8> {
    let mut body = Vec::new();
    put_str(&mut body, "MQTT");
    body.push(4); // protocol level 3.1.1
    body.push(0x02); // clean session
    body.extend_from_slice(&0u16.to_be_bytes()); // no keep-alive
    put_str(&mut body, client_id);
    packet(0x10, &body)
}

/// SUBSCRIBE to `filter` at QoS 0, as packet `id`.
pub fn subscribe(id: u16, filter: &str) -> Vec<u8> {
    let mut body = id.to_be_bytes().to_vec();
    put_str(&mut body, filter);
    body.push(0);
    packet(0x82, &body)
}

/// A QoS 0 PUBLISH of `payload` to `topic`.
pub fn publish(topic: &str, payload: &[u8]) -> Vec<u8> {
    let mut body = Vec::with_capacity(topic.len() + payload.len() + 2);
    put_str(&mut body, topic);
    body.extend_from_slice(payload);
    packet(0x30, &body)
}

/// Reads packets off a byte stream, bounded.
#[derive(Debug, Default)]
pub struct PacketReader {
    buf: Vec<u8>,
}

impl PacketReader {
    /// Takes `bytes`, and calls `each` with every whole packet they end.
    pub fn push(&mut self, bytes: &[u8], mut each: impl FnMut(Incoming)) -> Result<(), MqttError> {
        self.buf.extend_from_slice(bytes);
        let mut start = 0;
        loop {
            let rest = &self.buf[start..];
            let Some((len, header)) = remaining_length(rest)? else {
                break;
            };
            if len > MAX_PACKET {
                return Err(MqttError::TooLarge(len));
            }
            if rest.len() < header + len {
                break;
            }
            let first = rest[0];
            each(decode(first, &rest[header..header + len])?);
            start += header + len;
        }
        self.buf.drain(..start);
        Ok(())
    }
}

/// The remaining length and the fixed header's size, or `None` if more
/// bytes are needed.
fn remaining_length(b: &[u8]) -> Result<Option<(usize, usize)>, MqttError> {
    let mut n = 0usize;
    for i in 0..4 {
        let Some(&byte) = b.get(1 + i) else { return Ok(None) };
        n |= usize::from(byte & 0x7f) << (7 * i);
        if byte & 0x80 == 0 {
            return Ok(Some((n, 2 + i)));
        }
    }
    if b.len() > 4 {
        Err(MqttError::LengthTooLong)
    } else {
        Ok(None)
    }
}

fn decode(first: u8, body: &[u8]) -> Result<Incoming, MqttError> {
    match first >> 4 {
        2 => body
            .get(1)
            .map(|&code| Incoming::ConnAck(code))
            .ok_or(MqttError::Malformed("CONNACK")),
        9 => body
            .get(..2)
            .map(|id| Incoming::SubAck(u16::from_be_bytes([id[0], id[1]])))
            .ok_or(MqttError::Malformed("SUBACK")),
        3 => {
            if first & 0x06 != 0 {
                return Err(MqttError::Malformed("PUBLISH (QoS above 0)"));
            }
            let len = body
                .get(..2)
                .map(|l| usize::from(u16::from_be_bytes([l[0], l[1]])))
                .ok_or(MqttError::Malformed("PUBLISH"))?;
            let topic = body.get(2..2 + len).ok_or(MqttError::Malformed("PUBLISH"))?;
            Ok(Incoming::Publish {
                topic: String::from_utf8_lossy(topic).into_owned(),
                payload: body[2 + len..].to_vec(),
            })
        }
        other => Ok(Incoming::Other(other)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packets_are_laid_out_as_mqtt_3_1_1_says() {
        assert_eq!(
            connect("b1"),
            [0x10, 14, 0, 4, b'M', b'Q', b'T', b'T', 4, 2, 0, 0, 0, 2, b'b', b'1']
        );
        assert_eq!(subscribe(7, "a/+"), [0x82, 8, 0, 7, 0, 3, b'a', b'/', b'+', 0]);
        assert_eq!(publish("t", b"xy"), [0x30, 5, 0, 1, b't', b'x', b'y']);
        // A remaining length of 200 takes two bytes: 200 = 72 + 128.
        let long = publish("t", &[0u8; 197]);
        assert_eq!(&long[..3], &[0x30, 0xc8, 0x01]);
    }

    #[test]
    fn packets_are_read_whole_however_the_bytes_come() {
        let mut stream = vec![0x20, 2, 0, 0, 0x90, 3, 0, 7, 0];
        stream.extend(publish("chorus/mean", b"1:2:3;"));
        stream.extend(publish("t", &[9u8; 300]));
        for chunk in [1, 2, 5, stream.len()] {
            let mut r = PacketReader::default();
            let mut got = Vec::new();
            for piece in stream.chunks(chunk) {
                r.push(piece, |p| got.push(p)).expect("valid");
            }
            assert_eq!(got.len(), 4, "in chunks of {chunk}");
            assert_eq!(got[0], Incoming::ConnAck(0));
            assert_eq!(got[1], Incoming::SubAck(7));
            assert_eq!(
                got[2],
                Incoming::Publish {
                    topic: "chorus/mean".into(),
                    payload: b"1:2:3;".to_vec()
                }
            );
            assert!(matches!(&got[3], Incoming::Publish { payload, .. } if payload.len() == 300));
        }
    }

    #[test]
    fn a_bad_packet_is_an_error_not_a_panic() {
        let mut r = PacketReader::default();
        assert_eq!(
            r.push(&[0x30, 0xff, 0xff, 0xff, 0xff, 0x01], |_| {}),
            Err(MqttError::LengthTooLong)
        );
        let mut r = PacketReader::default();
        assert_eq!(
            r.push(&[0x30, 0xff, 0xff, 0x7f], |_| {}),
            Err(MqttError::TooLarge(2_097_151))
        );
        let mut r = PacketReader::default();
        assert_eq!(
            r.push(&[0x30, 3, 0, 9, b'x'], |_| {}),
            Err(MqttError::Malformed("PUBLISH"))
        );
        let mut r = PacketReader::default();
        assert_eq!(
            r.push(&[0x32, 5, 0, 1, b't', 0, 1], |_| {}),
            Err(MqttError::Malformed("PUBLISH (QoS above 0)"))
        );
    }
}
