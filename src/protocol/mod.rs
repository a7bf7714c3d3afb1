//! The wire protocol, pure: parse and format every message.
//!
//! Version 1 is the paper's, byte for byte:
//!
//! ```text
//! robot → server:  time:x:ẋ:y:ẏ;
//! server → robot:  time:m_x:ṁ_x:m_y:ṁ_y:N:κ;
//! ```
//!
//! Extensions start with a word, so they never collide with version 1. The
//! specification, with examples that a test parses, is `docs/protocol.md`.
//!
//! * [`message`]: the messages, their parsing and formatting.
//! * [`framing`]: splitting a byte stream into messages, bounded.
//! * [`datagram`]: clock pings as UDP datagrams beside the connection.

pub mod auth;
pub mod datagram;
pub mod framing;
pub mod message;

pub use framing::{Frame, Framer};
pub use message::{
    valid_name, ClockReport, Cue, CycleMsg, Drives, ErrorCode, MeanMsg, Message, ParseError, PeerMsg, Posture,
    RefusedMsg, Role, ShowCue, StateMsg, Telemetry, MAX_MESSAGE_LEN, MAX_NAME_LEN, MAX_SERVER_LINE_LEN,
};
