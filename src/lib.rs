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
//! * [`swarm`]: the whole swarm in virtual time over a simulated network.
//! * [`choreo`]: choreographies: the NAO model, keys, files, validation,
//!   Choregraphe import and export.
//! * [`analysis`]: how synchronized a set of traces is.
//! * [`bounds`]: the ranges rates, periods and limits must fall in.
//! * `render` (feature `studio`): the 3D view on wgpu.
//! * `studio` (feature `studio`): the desktop app.
//! * [`live`]: an embedded server, simulated robots and a watcher, on
//!   threads, for the studio and the demo.
//! * [`music`]: the synthesizer, WAV, tempo and beat detection (pure).
//! * [`plot`]: PNG figures of a run (spread over time, sweeps).
//! * [`hostile`]: hostile load on a server and honest probes that measure
//!   it (`chorus bench hostile`, the security tests).
//! * [`udp_batch`]: many datagrams to a system call (`sendmmsg`,
//!   `recvmmsg`), for the datagram transport and the load generator.

// `!(a <= b)` is how this crate says "not known to be within": it is true
// for NaN, which a plain `a > b` would let through. Deliberate everywhere.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod analysis;
pub mod bounds;
pub mod choreo;
pub mod clock;
pub mod fsutil;
pub mod hostile;
pub mod live;
pub mod load;
pub mod music;
pub mod plot;
pub mod protocol;
pub mod quorum;
#[cfg(feature = "studio")]
pub mod render;
pub mod robot;
#[cfg(feature = "studio")]
pub mod studio;
pub mod swarm;
pub mod sync;
mod threads;
pub mod udp_batch;
