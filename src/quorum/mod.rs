//! The quorum server: one table of every participant's latest state, a
//! fixed-rate broadcast of the group mean, and the operator's commands.
//!
//! * [`table`]: the pure part, shared with the swarm simulator: who is
//!   connected, their latest states, the mean, the peer stream, and what each
//!   incoming message does.
//! * [`server`]: the tokio TCP server around it.

pub mod server;
pub mod table;

pub use server::{run, Listeners, ServerConfig};
pub use table::{Action, Admission, Participant, QuorumTable, DEFAULT_SILENCE_S};
