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
//! * [`motion`] (pure): the pose 150 ms ahead as a joint command, clamped
//!   to the joints' limits; the cycle counter.
//! * [`sink`]: where commands go: a CSV trace, or ([`naoqi`]) a NAO
//!   through ALMotion, by a supervised bridge on libqi's Python binding.

pub mod agent;
pub mod core;
pub mod motion;
pub mod naoqi;
pub mod sink;
pub mod trace;

pub use agent::{
    run, run_dancing, run_music_leader, run_music_leader_following_cues, run_music_leader_live, run_music_leader_on,
    BrokenDance, Dancer, RobotConfig, RunSummary, DATAGRAM_RETRY_S, MEANS_WAIT_S,
};
pub use core::{join_target, loop_gain, AgentCore, Backoff, StepOutcome};
