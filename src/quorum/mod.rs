//! The quorum server: one table of every participant's latest state, a
//! fixed-rate broadcast of the group mean, and the operator's commands.
//!
//! * [`table`]: the pure part, shared with the swarm simulator: who is
//!   connected, their latest states, the mean, the peer stream, and what each
//!   incoming message does.
//! * [`server`]: the tokio server around it: the broadcaster, and the
//!   transports that feed the table and deliver each broadcast:
//! * [`stream`]: the paper's TCP connections;
//! * [`udp`]: the datagrams beside them (pings, states, means);
//! * [`zenoh`]: a show's key space on Zenoh (feature `zenoh`), where any
//!   number of quorum nodes hear the states and put their means.

pub mod server;
pub mod stream;
pub mod table;
pub mod udp;
pub mod zenoh;

pub use server::{run, Listeners, ServerConfig};
pub use stream::{ENGAGE_WITHIN_S, MESSAGE_BUDGET_PER_S, SEND_BUFFER_BYTES, WRITE_STALL_S};
pub use table::{Action, Admission, Participant, QuorumTable, DEFAULT_SILENCE_S};
