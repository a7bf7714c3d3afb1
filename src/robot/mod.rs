//! The robot agent, as the paper builds it: two threads.
//!
//! * [`core`] (pure): one oscillator loop iteration — the mean extrapolated
//!   to the time of the state being stepped, the coupling N·ω·κ from the
//!   answer, a stale answer ignored, the leader never pulled, a non-finite
//!   state re-initialized — and the paper's initialization (predict the group
//!   1 s ahead, reach it in 1 s).
//! * [`agent`]: the oscillator thread, which never waits on the network, and
//!   the network thread, which sends the latest state, keeps the latest
//!   answer and reconnects with backoff.
//! * [`trace`]: the CSV trace of every oscillator step.

pub mod agent;
pub mod core;
pub mod trace;

pub use agent::{run, run_music_leader, RobotConfig, RunSummary};
pub use core::{join_target, AgentCore, StepOutcome};
