//! The leader oscillator, driven by the music's position (pure).
//!
//! The music's oscillator is not integrated: it is read off the playback
//! clock. At a fixed period T, position p seconds into the track has phase
//! φ = 2π·p/T and cycle index k = ⌊p/T⌋; on a beat map (a song whose tempo
//! moves) the phase moves by 2π/B from one beat to the next for B beats a
//! cycle, so that every cycle starts on its beat, and the leader shares its
//! speed there with the followers. The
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
    /// φ, in [0, 2π).
    pub phase: f64,
    /// The cycle index.
    pub cycle: i64,
    /// The message for the server.
    pub state: StateMsg,
    /// Its phase speed here, rad/s, to share with the followers where the
    /// tempo moves (a leader on a beat map); `None` at a fixed period.
    pub shared_omega: Option<f64>,
}

/// The music's oscillator: a fixed period, or a beat map it follows.
#[derive(Debug, Clone, PartialEq)]
pub struct MusicLeader {
    timing: Timing,
}

#[derive(Debug, Clone, PartialEq)]
enum Timing {
    Period(f64),
    /// A cycle is `per_cycle` beats; cycle 0 starts at beat `origin`.
    Beats {
        beats: std::sync::Arc<[f64]>,
        per_cycle: f64,
        origin: usize,
    },
}

impl MusicLeader {
    /// A leader of period `period_s`; `None` unless it is positive and finite.
    pub fn new(period_s: f64) -> Option<Self> {
        (period_s.is_finite() && period_s > 0.0).then_some(Self {
            timing: Timing::Period(period_s),
        })
    }

    /// A leader that follows `beats` (music times, s, increasing), a cycle
    /// every `per_cycle` beats from beat `origin` (the first downbeat): the
    /// phase moves by 2π/`per_cycle` from one beat to the next, so every
    /// cycle starts on its beat however the tempo moves. Between beats the
    /// speed is constant; before the first and after the last, the nearest
    /// spacing goes on. `None` for fewer than two beats, beats that are not
    /// finite and increasing, or a `per_cycle` that is not a positive
    /// whole number.
    pub fn on_beats(beats: &[f64], per_cycle: usize, origin: usize) -> Option<Self> {
        let sound = beats.len() >= 2
            && beats.iter().all(|b| b.is_finite())
            && beats.windows(2).all(|w| w[1] > w[0])
            && per_cycle > 0
            && origin < beats.len();
        sound.then(|| Self {
            timing: Timing::Beats {
                beats: beats.into(),
                per_cycle: per_cycle as f64,
                origin,
            },
        })
    }

    /// [`Self::on_beats`] with cycle 0 on the first of `downbeats` (a
    /// subset of `beats`; the first beat where none is one).
    pub fn on_beat_map(beats: &[f64], downbeats: &[f64], per_cycle: usize) -> Option<Self> {
        let origin = downbeats
            .first()
            .and_then(|d| beats.iter().position(|b| b == d))
            .unwrap_or(0);
        Self::on_beats(beats, per_cycle, origin)
    }

    /// The period T, seconds: at a beat map, the median beat spacing's.
    pub fn period_s(&self) -> f64 {
        match &self.timing {
            Timing::Period(p) => *p,
            Timing::Beats { beats, per_cycle, .. } => {
                let mut gaps: Vec<f64> = beats.windows(2).map(|w| w[1] - w[0]).collect();
                gaps.sort_by(f64::total_cmp);
                per_cycle * gaps[gaps.len() / 2]
            }
        }
    }

    /// Cycles since cycle 0 began at music position `p`, and the speed
    /// there, rad/s.
    fn turns(&self, p: f64) -> (f64, f64) {
        match &self.timing {
            Timing::Period(period) => (p / period, TAU / period),
            Timing::Beats {
                beats,
                per_cycle,
                origin,
            } => {
                let n = beats.len();
                // The segment [b_i, b_i+1) holding p (the first or the last
                // one outside the beats).
                let i = beats.partition_point(|b| *b <= p).saturating_sub(1).min(n - 2);
                let gap = beats[i + 1] - beats[i];
                let beat = i as f64 + (p - beats[i]) / gap;
                ((beat - *origin as f64) / per_cycle, TAU / (per_cycle * gap))
            }
        }
    }

    /// The leader at a clock reading, stamped with shared time `time`.
    pub fn at(&self, reading: ClockReading, time: f64) -> LeaderState {
        let (turns, speed) = self.turns(reading.position_s);
        let cycle = turns.floor();
        // Within [0, 2π): the product can round up to 2π.
        let phase = ((turns - cycle) * TAU).min(crate::protocol::CycleMsg::MAX_PHASE);
        let omega = if reading.playing { speed } else { 0.0 };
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
            shared_omega: matches!(self.timing, Timing::Beats { .. }).then_some(speed),
        }
    }
}

/// How a music leader's playback follows the operator's cues (a leader
/// away from the studio, `chorus leader`): armed, the music goes back to
/// its start and waits; at the start's server time it plays; ended, it
/// stops. Before any cue it plays as it was started.
pub struct CueFollower {
    transport: std::sync::Arc<super::playback::Transport>,
    /// The cue last acted on (each acts once: the operator may still seek
    /// or play by hand in between).
    done: Option<crate::protocol::ShowCue>,
}

impl CueFollower {
    /// Follows the cues on `transport`.
    pub fn new(transport: std::sync::Arc<super::playback::Transport>) -> Self {
        Self { transport, done: None }
    }

    /// The cue `cue` as of server time `server_now`.
    pub fn follow(&mut self, cue: Option<crate::protocol::ShowCue>, server_now: f64) {
        use crate::protocol::ShowCue;
        let Some(c) = cue else { return };
        if self.done == Some(c) {
            return;
        }
        match c {
            ShowCue::Armed(_) => {
                self.transport.pause();
                self.transport.seek(0.0);
            }
            ShowCue::Start { time, .. } => {
                if server_now < time {
                    return;
                }
                self.transport.play();
            }
            ShowCue::Ended(_) => self.transport.pause(),
        }
        self.done = Some(c);
    }
}

/// The period of one cycle of [`BEATS_PER_CYCLE`] beats at `bpm`.
pub fn period_from_tempo(bpm: f64) -> Option<f64> {
    (bpm.is_finite() && bpm > 0.0).then(|| BEATS_PER_CYCLE * 60.0 / bpm)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_music_waits_when_armed_plays_at_the_start_and_stops_at_the_end() {
        use crate::protocol::ShowCue;
        use std::sync::Arc;
        let t = Arc::new(crate::music::playback::Transport::new(
            crate::music::playback::Pcm::silence(10.0),
            false,
            0.0,
        ));
        t.play();
        t.seek(3.0);
        let mut f = CueFollower::new(t.clone());
        f.follow(None, 0.0);
        assert!(t.is_playing(), "no cue: as it was started");
        f.follow(Some(ShowCue::Armed(1.0)), 1.0);
        assert!(!t.is_playing());
        assert!(
            crate::music::playback::MusicClock::reading(t.as_ref()).position_s.abs() < 1e-9,
            "back at its start"
        );
        let start = ShowCue::Start { time: 5.0, cycle: 0 };
        f.follow(Some(start), 4.99);
        assert!(!t.is_playing(), "before the start");
        f.follow(Some(start), 5.0);
        assert!(t.is_playing(), "at the start");
        // Once: paused by hand after the start, it stays paused.
        t.pause();
        f.follow(Some(start), 6.0);
        assert!(!t.is_playing());
        t.play();
        f.follow(Some(ShowCue::Ended(7.0)), 7.0);
        assert!(!t.is_playing(), "ended");
    }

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

    /// On a beat map whose tempo ramps, every cycle starts on its beat and
    /// the speed is that of the beat it is in.
    #[test]
    fn a_leader_on_a_beat_map_starts_each_cycle_on_its_beat() {
        // A pick-up beat, then beats 0.5 s apart slowing by 2 % a beat.
        let mut beats = vec![0.3, 0.8];
        while beats.len() < 40 {
            let (a, b) = (beats[beats.len() - 2], beats[beats.len() - 1]);
            beats.push(b + (b - a) * 1.02);
        }
        let l = MusicLeader::on_beats(&beats, 4, 1).expect("beats");
        for (k, start) in beats.iter().skip(1).step_by(4).enumerate() {
            let s = l.at(reading(*start, true), 0.0);
            let at_start = s.phase.min(TAU - s.phase);
            assert!(at_start < 1e-9, "cycle {k} starts {at_start} rad off its beat");
            assert!(s.cycle == k as i64 || (s.cycle == k as i64 - 1 && s.phase > 6.0));
        }
        // Halfway between beats 5 and 6, the speed is that segment's.
        let mid = (beats[5] + beats[6]) / 2.0;
        let s = l.at(reading(mid, true), 0.0);
        let speed = s.shared_omega.expect("shared");
        assert!((speed - TAU / (4.0 * (beats[6] - beats[5]))).abs() < 1e-12);
        assert!((s.state.dx.hypot(s.state.dy) - speed).abs() < 1e-9);
        // The pick-up is the end of cycle −1.
        assert_eq!(l.at(reading(0.5, true), 0.0).cycle, -1);
        // A fixed period shares no speed; bad maps are refused.
        assert_eq!(
            MusicLeader::new(2.0).map(|l| l.at(reading(1.0, true), 0.0).shared_omega),
            Some(None)
        );
        assert!(MusicLeader::on_beats(&[1.0], 4, 0).is_none());
        assert!(MusicLeader::on_beats(&[1.0, 1.0, 2.0], 4, 0).is_none());
        assert!(MusicLeader::on_beats(&[1.0, 2.0, f64::NAN], 4, 0).is_none());
        assert!(MusicLeader::on_beats(&[1.0, 2.0], 0, 0).is_none());
    }

    #[test]
    fn a_bar_of_four_beats_makes_the_period() {
        assert_eq!(period_from_tempo(120.0), Some(2.0));
        assert_eq!(period_from_tempo(0.0), None);
    }
}
