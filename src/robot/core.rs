//! One robot's oscillator logic, pure: everything the oscillator loop decides,
//! given the time and the latest answer from the server.

use crate::protocol::{MeanMsg, StateMsg};
use crate::sync::{Integrator, Oscillator, Prediction, TimedState, Vec2};

/// The result of one loop iteration: what to send, what to command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// The new state, stamped with the time it stands for, with the free-flow
    /// derivative: the message for the server.
    pub state: StateMsg,
    /// The phase φ = atan2(y, x) to command; always finite.
    pub phase: f64,
    /// Whether the step was coupled to a fresh mean.
    pub coupled: bool,
    /// N of the answer used (0 when uncoupled).
    pub n: u32,
    /// κ of the answer used (0 when uncoupled).
    pub kappa: f64,
    /// Whether the state had to be re-initialized this step.
    pub reinitialized: bool,
}

/// How a robot waits between tries to reach a server that is gone: 0.1 s,
/// doubling to 2 s, and 0.1 s again once connected. One schedule for the
/// agent and for the swarm lab's robots, so the lab's outage figures count
/// the reconnection a real robot makes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backoff {
    next_s: f64,
}

impl Default for Backoff {
    fn default() -> Self {
        Self::new()
    }
}

impl Backoff {
    /// The first wait, s.
    pub const FIRST_S: f64 = 0.1;
    /// The longest wait, s.
    pub const MAX_S: f64 = 2.0;

    /// A schedule at its first wait.
    pub fn new() -> Self {
        Self { next_s: Self::FIRST_S }
    }

    /// Connected: the next loss starts from the first wait again.
    pub fn reset(&mut self) {
        self.next_s = Self::FIRST_S;
    }

    /// The wait before the next try, s; the one after is twice as long, up
    /// to [`Self::MAX_S`].
    pub fn next_wait_s(&mut self) -> f64 {
        let wait = self.next_s;
        self.next_s = (wait * 2.0).min(Self::MAX_S);
        wait
    }
}

/// A robot's oscillator and how it steps.
#[derive(Debug, Clone)]
pub struct AgentCore {
    osc: Oscillator,
    /// The shared-clock time the state stands for.
    state_time: f64,
    /// A leader shares its state and is never pulled.
    pub leader: bool,
    /// How the oscillator is integrated.
    pub integrator: Integrator,
    /// How the mean is carried to the state's time.
    pub prediction: Prediction,
    /// An answer whose mean is older than this (seconds) is ignored.
    pub stale_s: f64,
    /// How old the group's news typically is when it arrives (the median
    /// round trip the pings measure), seconds; `None` where nothing
    /// measures it. It caps the gain ([`loop_gain`]).
    pub loop_delay_s: Option<f64>,
    last_good_phase: f64,
    reinitializations: u64,
}

impl AgentCore {
    /// An oscillator of period `period_s` at phase `phase`, standing for
    /// shared time `time`.
    pub fn new(period_s: f64, phase: f64, time: f64) -> Self {
        let phase = if phase.is_finite() { phase } else { 0.0 };
        Self {
            osc: Oscillator::with_period(period_s, phase),
            state_time: time,
            leader: false,
            integrator: Integrator::Stable,
            prediction: Prediction::Linear,
            stale_s: 1.0,
            loop_delay_s: None,
            last_good_phase: phase,
            reinitializations: 0,
        }
    }

    /// The oscillator.
    pub fn oscillator(&self) -> &Oscillator {
        &self.osc
    }

    /// Runs at speed `omega` from now on (the leader's, shared while the
    /// music's tempo moves); the state stays where it is.
    pub fn set_omega(&mut self, omega: f64) {
        if omega.is_finite() && omega > 0.0 {
            self.osc.omega = omega;
        }
    }

    /// The time the state stands for.
    pub fn state_time(&self) -> f64 {
        self.state_time
    }

    /// How many times a broken state was re-initialized.
    pub fn reinitializations(&self) -> u64 {
        self.reinitializations
    }

    /// The state as it goes on the wire.
    pub fn state_msg(&self) -> StateMsg {
        StateMsg::from_timed(&TimedState {
            time: self.state_time,
            pos: self.osc.state,
            vel: self.osc.free_derivative(),
        })
    }

    /// Puts the oscillator on its limit cycle at `phase`, standing for `time`
    /// (after a fall, or the paper's initialization).
    pub fn reset(&mut self, phase: f64, time: f64) {
        let phase = if phase.is_finite() { phase } else { self.last_good_phase };
        self.osc.state = Vec2::from_phase(phase);
        self.state_time = time;
        self.last_good_phase = phase;
    }

    /// The coupling to apply to a state standing for `at`: the mean carried
    /// to `at` and the gain N·ω·κ ([`loop_gain`]: no more than π over the
    /// round trip), or `None` when the answer is missing,
    /// stale, empty or unusable.
    pub fn coupling(&self, answer: Option<&MeanMsg>, at: f64) -> Option<(Vec2, f64, u32, f64)> {
        let a = answer?;
        if self.leader || a.n == 0 || !(at - a.time <= self.stale_s) || !believable(a, self.osc.omega) {
            return None;
        }
        let mean = a.group_mean().predicted(self.prediction, at);
        let gain = loop_gain(f64::from(a.n) * self.osc.omega * a.kappa, self.loop_delay_s);
        (mean.is_finite() && gain.is_finite() && gain > 0.0).then_some((mean, gain, a.n, a.kappa))
    }

    /// One loop iteration at shared time `now`: steps the state from its own
    /// time to `now`, coupled to `answer` extrapolated to the time of the
    /// state being stepped (not to the end of the step).
    pub fn step(&mut self, now: f64, answer: Option<&MeanMsg>) -> StepOutcome {
        let dt = now - self.state_time;
        let coupling = self.coupling(answer, self.state_time);
        if dt.is_finite() && dt > 0.0 {
            self.osc
                .step(self.integrator, dt, coupling.map(|(m, gain, _, _)| (m, gain)));
            self.state_time = now;
        } else if dt.is_finite() && dt < 0.0 {
            // The clock went back: keep the state, follow the clock.
            self.state_time = now;
        }
        let mut reinitialized = false;
        if !self.osc.is_healthy() {
            // Never let a broken state reach a joint command: back onto the
            // cycle, at the group's phase when there is one, else where it was.
            let phase = coupling
                .map(|(m, ..)| m.phase())
                .filter(|p| p.is_finite())
                .unwrap_or(self.last_good_phase);
            self.reinitializations += 1;
            reinitialized = true;
            let t = if now.is_finite() { now } else { self.state_time };
            self.reset(phase, t);
        }
        let phase = self.osc.phase();
        self.last_good_phase = phase;
        let (n, kappa) = coupling.map(|(_, _, n, k)| (n, k)).unwrap_or((0, 0.0));
        StepOutcome {
            state: self.state_msg(),
            phase,
            coupled: coupling.is_some(),
            n,
            kappa,
            reinitialized,
        }
    }
}

/// The gain N·ω·κ a robot pulls with, held to at most π/τ where its news
/// of the group is a round trip τ old (`loop_delay_s`; `None`: not
/// measured, the paper's gain).
///
/// The group's common phase p obeys ṗ(t) = K·(p(t − τ) − p(t)): each
/// robot pulls towards the group as it was a round trip ago, predicted
/// along the free flow. Its shifts are all neutral (any common phase is a
/// show), so a pattern that passes once comes round again a round trip
/// later, weakened only by the first-order lag K/(K + iw) at its
/// frequency w. With K = 25 /s (8 robots, T = 2 s, κ = 1) and τ = 2.5 s,
/// the slowest echo (w = 2π/τ) keeps 99.5 % of itself each round: the
/// group rings by ±15 ms at the round trip's period forever, and each
/// robot, seeing it through its own jittered delay, is tens of ms off the
/// rest. At K = π/τ the same echo keeps 1/√5 ≈ 45 % a round, and is gone
/// in a few. On loopback or a LAN (τ of milliseconds) the cap is far above
/// N·ω·κ and changes nothing. docs/results.md (h, "Long and jittery delays") has the
/// measurements.
pub fn loop_gain(gain: f64, loop_delay_s: Option<f64>) -> f64 {
    match loop_delay_s.filter(|d| d.is_finite() && *d > 0.0) {
        Some(d) => gain.min(std::f64::consts::PI / d),
        None => gain,
    }
}

/// Whether a mean is one a quorum at about `omega` could have broadcast
/// (`sync::plausible`), with a κ in range: one that is not is ignored like a
/// stale one, never followed.
pub fn believable(answer: &MeanMsg, omega: f64) -> bool {
    let m = answer.group_mean();
    crate::bounds::KAPPA.contains(&answer.kappa) && crate::sync::plausible::check_mean(m.pos, m.vel, omega).is_ok()
}

/// The paper's initialization: from the group's mean `answer`, received when
/// the shared clock reads `now`, the phase the group will have `lead_s`
/// seconds later (the robot then has `lead_s` to reach it). The mean is first
/// carried to `now` by `prediction`, then turned by ω·lead_s along the limit
/// cycle (a straight line one second ahead would be far off the circle).
/// `None` when there is no group to join.
pub fn join_target(answer: &MeanMsg, now: f64, omega: f64, lead_s: f64, prediction: Prediction) -> Option<f64> {
    if answer.n == 0 || !believable(answer, omega) {
        return None;
    }
    let m = answer.group_mean().predicted(prediction, now);
    if !m.is_finite() || m.norm() < 1e-9 {
        return None;
    }
    Some(crate::sync::wrap_angle(m.phase() + omega * lead_s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_backoff_doubles_to_two_seconds_and_starts_again() {
        let mut b = Backoff::new();
        let waits: Vec<f64> = (0..7).map(|_| b.next_wait_s()).collect();
        assert_eq!(waits, [0.1, 0.2, 0.4, 0.8, 1.6, 2.0, 2.0]);
        b.reset();
        assert_eq!(b.next_wait_s(), 0.1);
    }
    use std::f64::consts::PI;

    fn mean_at(time: f64, phase: f64, n: u32, kappa: f64) -> MeanMsg {
        let osc = Oscillator::with_period(2.0, phase);
        let d = osc.free_derivative();
        MeanMsg {
            time,
            mx: osc.state.x,
            dmx: d.x,
            my: osc.state.y,
            dmy: d.y,
            n,
            kappa,
        }
    }

    #[test]
    fn a_follower_is_pulled_onto_the_mean_and_a_leader_is_not() {
        let mut f = AgentCore::new(2.0, 0.0, 0.0);
        let mut l = AgentCore::new(2.0, 0.0, 0.0);
        l.leader = true;
        let mut t = 0.0;
        for _ in 0..300 {
            t += 0.01;
            // A group 0.5 rad ahead, moving at ω.
            let m = mean_at(t - 0.01, 0.5 + PI * (t - 0.01), 4, 1.0);
            f.step(t, Some(&m));
            l.step(t, Some(&m));
        }
        let group = 0.5 + PI * t;
        assert!(crate::sync::wrap_angle(f.oscillator().phase() - group).abs() < 1e-3);
        assert!(crate::sync::wrap_angle(l.oscillator().phase() - PI * t).abs() < 1e-9);
    }

    #[test]
    fn a_stale_answer_is_ignored() {
        let mut f = AgentCore::new(2.0, 0.0, 10.0);
        let old = mean_at(8.5, 2.0, 4, 1.0);
        let out = f.step(10.01, Some(&old));
        assert!(!out.coupled);
        assert!((out.phase - PI * 0.01).abs() < 1e-9);
    }

    #[test]
    fn join_target_predicts_one_second_ahead() {
        let m = mean_at(100.0, 0.25, 3, 1.0);
        let phi = join_target(&m, 100.0, PI, 1.0, Prediction::Linear).expect("a group");
        assert!((crate::sync::wrap_angle(phi - (0.25 + PI))).abs() < 1e-9);
        assert_eq!(
            join_target(&MeanMsg { n: 0, ..m }, 100.0, PI, 1.0, Prediction::Linear),
            None
        );
    }

    #[test]
    fn the_gain_is_held_to_pi_over_the_round_trip() {
        let paper = 8.0 * std::f64::consts::PI;
        // Unmeasured, or measured as nothing: the paper's gain.
        for d in [None, Some(0.0), Some(-1.0), Some(f64::NAN), Some(f64::INFINITY)] {
            assert_eq!(loop_gain(paper, d), paper, "{d:?}");
        }
        // A LAN's round trip leaves it alone; a venue's long one holds it.
        assert_eq!(loop_gain(paper, Some(0.004)), paper);
        assert!((loop_gain(paper, Some(2.0)) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // And a coupling step uses the held gain.
        let mut f = AgentCore::new(2.0, 0.0, 0.0);
        let a = mean_at(0.0, 0.5, 8, 1.0);
        let (_, free_gain, ..) = f.coupling(Some(&a), 0.0).expect("coupled");
        assert!((free_gain - paper).abs() < 1e-9);
        f.loop_delay_s = Some(2.0);
        let (_, held, ..) = f.coupling(Some(&a), 0.0).expect("coupled");
        assert!((held - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}
