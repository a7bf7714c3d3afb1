//! The leader oscillator, driven by the music's position (pure).
//!
//! The music never changes pace, so its oscillator is not integrated: it is
//! read off the playback clock. At position p seconds into the track and
//! period T, the phase is φ = 2π·p/T and the cycle index k = ⌊p/T⌋; the
//! state is the point of the limit cycle at φ, X = (cos φ, sin φ), with the
//! free-flow derivative ω·(−sin φ, cos φ) while the music plays and zero while
//! it is paused (a paused leader stands, and the server's extrapolation of
//! it stands too). It joins the quorum as the leader: counted in the mean,
//! never pulled.

use std::f64::consts::TAU;

use super::playback::ClockReading;
use crate::protocol::StateMsg;
use crate::sync::{TimedState, Vec2};

/// Beats in one oscillator cycle when the period comes from the tempo: one
/// bar of 4/4, the demo's 2 s at 120 BPM.
pub const BEATS_PER_CYCLE: f64 = 4.0;

/// The leader's state at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderState {
    /// φ = 2π·p/T, in [0, 2π).
    pub phase: f64,
    /// The cycle index ⌊p/T⌋.
    pub cycle: i64,
    /// The message for the server.
    pub state: StateMsg,
}

/// The music's oscillator: a period and nothing else.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MusicLeader {
    period_s: f64,
}

impl MusicLeader {
    /// A leader of period `period_s`; `None` unless it is positive and finite.
    pub fn new(period_s: f64) -> Option<Self> {
        (period_s.is_finite() && period_s > 0.0).then_some(Self { period_s })
    }

    /// The period T, seconds.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// The leader at a clock reading, stamped with shared time `time`.
    pub fn at(&self, reading: ClockReading, time: f64) -> LeaderState {
        let turns = reading.position_s / self.period_s;
        let cycle = turns.floor();
        // Within [0, 2π): the product can round up to 2π.
        let phase = ((turns - cycle) * TAU).min(crate::protocol::CycleMsg::MAX_PHASE);
        let omega = if reading.playing { TAU / self.period_s } else { 0.0 };
        let pos = Vec2::from_phase(phase);
        let state = StateMsg::from_timed(&TimedState {
            time,
            pos,
            vel: Vec2::new(-pos.y, pos.x) * omega,
        });
        LeaderState {
            phase,
            cycle: cycle as i64,
            state,
        }
    }
}

/// The period of one cycle of [`BEATS_PER_CYCLE`] beats at `bpm`.
pub fn period_from_tempo(bpm: f64) -> Option<f64> {
    (bpm.is_finite() && bpm > 0.0).then(|| BEATS_PER_CYCLE * 60.0 / bpm)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(position_s: f64, playing: bool) -> ClockReading {
        ClockReading { position_s, playing }
    }

    #[test]
    fn the_phase_and_the_cycle_come_from_the_position() {
        let l = MusicLeader::new(2.0).expect("period");
        let s = l.at(reading(5.5, true), 100.0);
        assert_eq!(s.cycle, 2);
        assert!((s.phase - 0.75 * TAU).abs() < 1e-12);
        assert!((s.state.x - 0.0).abs() < 1e-12 && (s.state.y + 1.0).abs() < 1e-12);
        // Moving counter-clockwise at ω = π: at φ = 3π/2 the velocity is (π, 0).
        assert!((s.state.dx - std::f64::consts::PI).abs() < 1e-12 && s.state.dy.abs() < 1e-12);
        assert_eq!(s.state.time, 100.0);
    }

    #[test]
    fn a_paused_leader_stands_and_a_bad_period_is_refused() {
        let l = MusicLeader::new(2.0).expect("period");
        let s = l.at(reading(1.0, false), 0.0);
        assert_eq!((s.state.dx, s.state.dy), (0.0, 0.0));
        assert!(MusicLeader::new(0.0).is_none() && MusicLeader::new(f64::NAN).is_none());
        // Just before the start (the latency): the last cycle's end, index −1.
        let s = l.at(reading(-0.01, true), 0.0);
        assert_eq!(s.cycle, -1);
        assert!(s.phase > 0.99 * TAU);
    }

    #[test]
    fn a_bar_of_four_beats_makes_the_period() {
        assert_eq!(period_from_tempo(120.0), Some(2.0));
        assert_eq!(period_from_tempo(0.0), None);
    }
}
