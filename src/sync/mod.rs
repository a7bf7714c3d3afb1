//! The mathematics of the paper, pure: no I/O, no threads, no clock.
//!
//! * [`oscillator`]: the Andronov–Hopf oscillator with speed ω, its free flow
//!   f_ω, the follower law (quorum coupling N·ω·κ·(m − X)) and the leader
//!   (never pulled), integrated by the paper's explicit Euler step or by a
//!   step that stays stable however stiff the coupling is.
//! * [`prediction`]: extrapolation of a timestamped state (or of the group
//!   mean) to another time, along a straight line (the paper) or along the
//!   oscillator's rotation.
//! * [`mean`]: the quorum server's group mean over timestamped states.
//! * [`clock_offset`]: a participant's clock against the server's, from
//!   ping/pong round trips (the shortest ones, and the drift between them).
//! * [`plausible`]: what a state or a mean can honestly be (the disk, the
//!   free flow), for the server's and the robots' checks.
//! * [`health`] and [`alarms`]: the show's state at a glance and the
//!   operator's alarms, from the phases and reports the console sees.
//! * [`metrics`]: phase spread (RMS and max, in radians and milliseconds) and
//!   the order parameter r.

pub mod alarms;
pub mod clock_offset;
pub mod health;
pub mod mean;
pub mod metrics;
pub mod oscillator;
pub mod plausible;
pub mod prediction;

pub use mean::{group_mean, Contribution, GroupMean, MeanRule, TimedState};
pub use metrics::{phase_spread, wrap_angle, PhaseSpread};
pub use oscillator::{Integrator, Oscillator, Vec2};
pub use prediction::Prediction;
