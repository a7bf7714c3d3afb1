//! Chorus: a synchronization runtime and a choreography studio for a swarm
//! of NAO robots, after Bechon & Slotine, "Synchronization and quorum sensing
//! in a swarm of humanoid robots".
//!
//! Pure cores, thin I/O edges:
//!
//! * [`sync`]: the oscillator, the integrators, prediction, the quorum mean
//!   and the metrics (pure).
//! * [`protocol`]: every message, parsed and formatted, and the framing
//!   (pure).
//! * [`quorum`]: the server: its table (pure) and its tokio TCP loop.
//! * [`robot`]: the agent: its loop logic (pure), its two threads, its trace.
//! * [`analysis`]: how synchronized a set of traces is.

pub mod analysis;
pub mod clock;
pub mod protocol;
pub mod quorum;
pub mod robot;
pub mod sync;
