//! A causal beat tracker, for music heard live (a band through line-in or a
//! microphone): it sees the audio only up to now and announces each beat
//! at the time it predicts for it, before it sounds. Pure: audio in, beats
//! out, on the input's own time line (samples counted from the first).
//!
//! * **Onsets:** the same analysis as the whole-file tracker
//!   ([`super::spectrum::Analyzer`]), with what cannot be known yet made
//!   causal: the level the bands are compressed against is a running mean
//!   (ten seconds), and the envelope's local mean is the last quarter
//!   second's.
//! * **Tempo:** every quarter second, [`super::tempo::beat_period`] on the
//!   last eight seconds of onsets. A new tempo is taken at once when it is
//!   within 12 % of the one held, else only when two estimates in a row
//!   agree (a song is not expected to jump an octave).
//! * **Phase:** a cumulative score (Stark, Davies and Plumbley's real-time
//!   tracker): each frame's onset plus the best score one beat earlier,
//!   weighted by how close that was to one period. As the input nears the
//!   last beat announced, the score's last beats (a comb over it) give the
//!   latest beat heard, and the beat after the announced one is announced:
//!   the beats always reach past the input's clock.

use std::collections::VecDeque;

use super::spectrum::{compress, Analyzer, Bands};
use super::tempo::{beat_period, BPM_RANGE};

/// Onsets kept for the tempo, s.
const TEMPO_WINDOW_S: f64 = 8.0;
/// How often the tempo is estimated again, s.
const TEMPO_EVERY_S: f64 = 0.25;
/// The running level's time constant, s.
const LEVEL_S: f64 = 10.0;
/// The envelope's trailing mean, s.
const MEAN_S: f64 = 0.25;
/// The cumulative score's weight on the past (BTrack's α).
const ALPHA: f64 = 0.9;
/// How sharply the score prefers one period between beats.
const TIGHTNESS: f64 = 5.0;
/// The next beat is announced when the input is this close to the last
/// one announced, s.
const LEAD_S: f64 = 0.1;
/// A new tempo within this share of the one held is taken at once.
const SAME_TEMPO: f64 = 0.12;

/// A beat the tracker announced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Beat {
    /// When it falls, s on the input's time line.
    pub t: f64,
    /// When it was announced (the audio heard up to then), s.
    pub announced_s: f64,
    /// The beat period then, s.
    pub period_s: f64,
}

/// The causal tracker. Feed it audio with [`Tracker::push`].
pub struct Tracker {
    analyzer: Analyzer,
    sample_rate: f64,
    /// The last `n` samples (the analysis window).
    window: VecDeque<f32>,
    /// Samples heard.
    heard: u64,
    /// Samples until the next frame.
    to_next_frame: usize,
    /// The last `lag + 1` frames' compressed bands.
    bands: VecDeque<Bands>,
    level: Option<f64>,
    /// Raw flux of the last quarter second (for the trailing mean).
    recent: VecDeque<f64>,
    /// Onset envelope and cumulative score of the last eight seconds.
    onset: VecDeque<f64>,
    score: VecDeque<f64>,
    /// The envelope's running scale (mean square).
    scale: f64,
    /// Frames analysed.
    frames: u64,
    /// The beat period held, frames, and one waiting for a second opinion.
    period: Option<f64>,
    candidate: Option<f64>,
    /// The last beat announced, in frames (fractional; it may lie ahead).
    last: Option<f64>,
}

impl Tracker {
    /// A tracker for mono audio at `sample_rate`.
    pub fn new(sample_rate: u32) -> Self {
        let analyzer = Analyzer::new(sample_rate);
        let n = analyzer.n;
        Self {
            sample_rate: f64::from(sample_rate.max(1)),
            window: VecDeque::with_capacity(n),
            heard: 0,
            to_next_frame: n,
            bands: VecDeque::new(),
            level: None,
            recent: VecDeque::new(),
            onset: VecDeque::new(),
            score: VecDeque::new(),
            scale: 0.0,
            frames: 0,
            period: None,
            candidate: None,
            last: None,
            analyzer,
        }
    }

    /// The tempo held, BPM.
    pub fn bpm(&self) -> Option<f64> {
        self.period.map(|p| 60.0 * self.analyzer.rate / p)
    }

    /// The time of frame `k`'s centre, s.
    fn frame_time(&self, k: f64) -> f64 {
        k / self.analyzer.rate + self.analyzer.centre_s()
    }

    /// Hears `samples` (mono, the next ones after those heard); returns the
    /// beats announced while hearing them.
    pub fn push(&mut self, samples: &[f32]) -> Vec<Beat> {
        let mut out = Vec::new();
        let n = self.analyzer.n;
        for &x in samples {
            if self.window.len() == n {
                self.window.pop_front();
            }
            self.window.push_back(if x.is_finite() { x } else { 0.0 });
            self.heard += 1;
            self.to_next_frame -= 1;
            if self.to_next_frame == 0 {
                self.to_next_frame = self.analyzer.hop;
                self.frame(&mut out);
            }
        }
        out
    }

    fn frame(&mut self, out: &mut Vec<Beat>) {
        let input: Vec<f32> = self.window.iter().copied().collect();
        let (mut bands, _) = self.analyzer.frame(&input);
        let rate = self.analyzer.rate;
        // The level: a running mean of the band power.
        let mean = bands.iter().sum::<f64>() / bands.len() as f64;
        let k = 1.0 / (LEVEL_S * rate);
        let level = match self.level {
            Some(l) => l + k * (mean - l),
            None => mean,
        };
        self.level = Some(level);
        compress(&mut bands, (level * 1e-3).max(1e-20));
        let lag = self.analyzer.lag();
        self.bands.push_back(bands);
        if self.bands.len() > lag + 1 {
            self.bands.pop_front();
        }
        let raw = if self.bands.len() == lag + 1 {
            self.analyzer.flux(&self.bands[lag], &self.bands[0]).0
        } else {
            0.0
        };
        // The trailing mean removed, scaled by the running RMS.
        self.recent.push_back(raw);
        if self.recent.len() as f64 > MEAN_S * rate {
            self.recent.pop_front();
        }
        let local = self.recent.iter().sum::<f64>() / self.recent.len() as f64;
        let o = (raw - local).max(0.0);
        self.scale += (o * o - self.scale) / (LEVEL_S * rate).min(self.frames as f64 + 1.0);
        let o = if self.scale > 0.0 { o / self.scale.sqrt() } else { 0.0 };
        let keep = (TEMPO_WINDOW_S * rate) as usize;
        self.onset.push_back(o);
        if self.onset.len() > keep {
            self.onset.pop_front();
            self.score.pop_front();
        }
        self.frames += 1;
        let now = self.frames as f64 - 1.0;

        if self.frames % ((TEMPO_EVERY_S * rate) as u64).max(1) == 0 {
            self.estimate_tempo();
        }
        // The cumulative score of this frame.
        let c = match self.period {
            Some(p) => {
                let len = self.score.len();
                let (lo, hi) = ((p / 2.0).round() as usize, (2.0 * p).round() as usize);
                let best = (lo.max(1)..=hi.min(len))
                    .map(|d| {
                        let w = (-0.5 * (TIGHTNESS * (d as f64 / p).ln()).powi(2)).exp();
                        w * self.score[len - d]
                    })
                    .fold(0.0, f64::max);
                (1.0 - ALPHA) * o + ALPHA * best
            }
            None => o,
        };
        self.score.push_back(c);

        let Some(p) = self.period else {
            return;
        };
        // As the input nears the last beat announced, announce the one
        // after it: the beats always reach past the input's clock, so the
        // leader's segment holding the clock is known before the clock
        // gets there, and a new beat never moves it (a wrong one shows as
        // one beat's tempo, never as a step in phase).
        let heard = self.heard_s();
        let due = match self.last {
            Some(last) => self.frame_time(last) <= heard + LEAD_S,
            None => self.score.len() as f64 >= 2.0 * p,
        };
        if due {
            let latest = self.latest_beat(p, now);
            let floor = self.last.map_or(f64::NEG_INFINITY, |l| l + p / 2.0);
            let mut next = latest + p;
            // After the last (by half a period at least), and ahead of
            // what has been heard.
            while next <= floor || self.frame_time(next) <= heard {
                next += p;
            }
            out.push(Beat {
                t: self.frame_time(next),
                announced_s: heard,
                period_s: p / rate,
            });
            self.last = Some(next);
        }
    }

    fn heard_s(&self) -> f64 {
        self.heard as f64 / self.sample_rate
    }

    /// The latest beat up to `now` (frames): the phase whose comb over the
    /// last four periods of the cumulative score is strongest.
    fn latest_beat(&self, p: f64, now: f64) -> f64 {
        let len = self.score.len();
        let at = |back: f64| -> f64 {
            let i = len as f64 - 1.0 - back;
            if i < 0.0 {
                return 0.0;
            }
            let (f, j) = (i.fract(), i.floor() as usize);
            let a = self.score.get(j).copied().unwrap_or(0.0);
            let b = self.score.get(j + 1).copied().unwrap_or(a);
            a * (1.0 - f) + b * f
        };
        let steps = p.ceil() as usize;
        // Ties go to the most recent phase (`max_by` keeps the last).
        let best = (0..steps)
            .rev()
            .map(|d| d as f64)
            .max_by(|a, b| {
                let s = |d: f64| (0..4).map(|k| at(d + k as f64 * p) * 0.8f64.powi(k)).sum::<f64>();
                s(*a).total_cmp(&s(*b))
            })
            .unwrap_or(0.0);
        now - best
    }

    fn estimate_tempo(&mut self) {
        let rate = self.analyzer.rate;
        let max_lag = 60.0 / BPM_RANGE.0 * rate;
        if (self.onset.len() as f64) < max_lag * 4.0 {
            return;
        }
        let env: Vec<f64> = self.onset.iter().copied().collect();
        // Silence (or a steady tone) has no beat to find.
        if env.iter().sum::<f64>() < 1e-6 * env.len() as f64 {
            return;
        }
        let Some(found) = beat_period(&env, rate) else {
            return;
        };
        match self.period {
            Some(p) if (found / p - 1.0).abs() <= SAME_TEMPO => {
                // Follow slowly within the same tempo (a ramp), not jumpily.
                self.period = Some(p + 0.5 * (found - p));
                self.candidate = None;
            }
            None => self.period = Some(found),
            Some(_) => match self.candidate {
                Some(c) if (found / c - 1.0).abs() <= SAME_TEMPO => {
                    self.period = Some(found);
                    self.candidate = None;
                }
                _ => self.candidate = Some(found),
            },
        }
    }
}

/// Beats heard live, shared by the thread that hears the audio and the
/// leader's loop: the tracker (its own lock: the analysis never holds up
/// the leader), and what it published: every beat announced so far, the
/// leader on them, and the input's clock (the samples heard, and when the
/// last of them came).
pub struct LiveBeats {
    tracker: std::sync::Mutex<Tracker>,
    published: std::sync::Mutex<Published>,
    per_cycle: usize,
}

struct Published {
    beats: Vec<f64>,
    /// The leader on `beats`, made again only when a beat is added.
    leader: Option<super::leader::MusicLeader>,
    bpm: Option<f64>,
    rate: f64,
    samples: u64,
    at: std::time::Instant,
    /// The last position read: the clock never goes back.
    read: f64,
}

/// How far the input's clock runs on past the last samples heard before it
/// waits for more (an input that stalls does not run the leader ahead:
/// the leader stops moving).
const INPUT_GAP_S: f64 = 0.2;

fn locked<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl LiveBeats {
    /// For mono input at `sample_rate`, a cycle every `per_cycle` beats.
    pub fn new(sample_rate: u32, per_cycle: usize) -> Self {
        Self {
            tracker: std::sync::Mutex::new(Tracker::new(sample_rate)),
            published: std::sync::Mutex::new(Published {
                beats: Vec::new(),
                leader: None,
                bpm: None,
                rate: f64::from(sample_rate.max(1)),
                samples: 0,
                at: std::time::Instant::now(),
                read: 0.0,
            }),
            per_cycle: per_cycle.max(1),
        }
    }

    /// Hears the next `samples` (mono), come now.
    pub fn hear(&self, samples: &[f32]) {
        self.hear_at(samples, std::time::Instant::now());
    }

    /// Hears the next `samples` (mono), come at `at`.
    pub fn hear_at(&self, samples: &[f32], at: std::time::Instant) {
        let (found, bpm) = {
            let mut t = locked(&self.tracker);
            (t.push(samples), t.bpm())
        };
        let mut p = locked(&self.published);
        if !found.is_empty() {
            p.beats.extend(found.iter().map(|b| b.t));
            p.leader = super::leader::MusicLeader::on_beats(&p.beats, self.per_cycle, 0);
        }
        p.bpm = bpm;
        p.samples += samples.len() as u64;
        p.at = at;
    }

    /// The beats announced so far, s on the input's time line.
    pub fn beats(&self) -> Vec<f64> {
        locked(&self.published).beats.clone()
    }

    /// The tempo held, BPM.
    pub fn bpm(&self) -> Option<f64> {
        locked(&self.published).bpm
    }

    /// The leader on the beats announced so far (they reach past the
    /// input's clock): cycle 0 starts on the first beat announced. None
    /// before two beats.
    pub fn leader(&self) -> Option<super::leader::MusicLeader> {
        locked(&self.published).leader.clone()
    }
}

impl super::playback::MusicClock for LiveBeats {
    /// The input's time now: the samples heard, and the time since the
    /// last of them came (at most [`INPUT_GAP_S`]), never going back. It
    /// holds at 0 until two beats are known, and stops when the input does.
    fn reading(&self) -> super::playback::ClockReading {
        let mut p = locked(&self.published);
        if p.leader.is_none() {
            return super::playback::ClockReading {
                position_s: 0.0,
                playing: false,
            };
        }
        let since = p.at.elapsed().as_secs_f64();
        let position = (p.samples as f64 / p.rate + since.min(INPUT_GAP_S)).max(p.read);
        p.read = position;
        super::playback::ClockReading {
            position_s: position,
            playing: since < INPUT_GAP_S,
        }
    }
}

/// The beats a file's `samples` (mono at `sample_rate`) get from the
/// tracker when heard as if live, `chunk` samples at a time.
pub fn track(samples: &[f32], sample_rate: u32, chunk: usize) -> Vec<Beat> {
    let mut tracker = Tracker::new(sample_rate);
    samples.chunks(chunk.max(1)).flat_map(|c| tracker.push(c)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clicks(bpm: f64, seconds: f64, sr: u32) -> (Vec<f32>, Vec<f64>) {
        let mut s = vec![0.0f32; (seconds * f64::from(sr)) as usize];
        let step = 60.0 / bpm;
        let mut beats = Vec::new();
        let mut t = 0.5;
        while t < seconds - 0.1 {
            let at = (t * f64::from(sr)) as usize;
            for i in 0..300.min(s.len() - at) {
                s[at + i] += (0.8 * (-(i as f64) / 60.0).exp() * (i as f64 * 0.7).sin()) as f32;
            }
            beats.push(t);
            t += step;
        }
        (s, beats)
    }

    /// Clicks at 100 BPM: after a few seconds every beat is announced
    /// before it falls, within 30 ms of it.
    #[test]
    fn clicks_are_announced_before_they_fall() {
        let sr = 22_050;
        let (s, truth) = clicks(100.0, 30.0, sr);
        let beats = track(&s, sr, 512);
        let bpm = 60.0 / beats.last().expect("beats").period_s;
        assert!((bpm - 100.0).abs() < 1.5, "{bpm} BPM");
        // (A beat predicted past the last click is a beat that never came.)
        let end = truth.last().copied().unwrap_or(0.0) + 0.3;
        let late: Vec<&Beat> = beats.iter().filter(|b| b.t > 10.0 && b.t < end).collect();
        assert!(late.len() > 25, "{} beats after 10 s", late.len());
        for b in &late {
            let nearest = truth.iter().map(|t| (t - b.t).abs()).fold(f64::INFINITY, f64::min);
            assert!(nearest < 0.03, "a beat at {:.3} s is {nearest:.3} s off", b.t);
            assert!(
                b.announced_s < b.t,
                "announced at {:.3} s for {:.3} s",
                b.announced_s,
                b.t
            );
        }
        let f = super::super::tempo::f_measure(&truth, &beats.iter().map(|b| b.t).collect::<Vec<_>>(), 0.07);
        assert!(f > 0.85, "F {f}");
    }

    /// The leader on live beats: once the beat is found, every fourth
    /// click starts a cycle and the others fall on quarter turns (within
    /// 30 ms of phase), and the speed shared is the clicks' tempo.
    #[test]
    fn the_live_leader_turns_a_quarter_a_beat() {
        use crate::music::playback::ClockReading;
        let sr = 22_050;
        let (s, truth) = clicks(120.0, 24.0, sr);
        let live = LiveBeats::new(sr, 4);
        for c in s.chunks(441) {
            live.hear(c);
        }
        let leader = live.leader().expect("a leader");
        let period = 4.0 * 0.5;
        let first = live.beats()[0];
        for &t in truth.iter().filter(|t| **t > 10.0 && **t < 22.0) {
            let l = leader.at(
                ClockReading {
                    position_s: t,
                    playing: true,
                },
                t,
            );
            let quarter = std::f64::consts::TAU / 4.0;
            let off = (l.phase / quarter - (l.phase / quarter).round()).abs() * quarter;
            let ms = off / std::f64::consts::TAU * period * 1e3;
            assert!(ms < 30.0, "at {t:.2} s the phase is {ms:.1} ms off a quarter turn");
            // Cycle k starts on beat 4k from the first beat heard.
            let beats_since = ((t - first) / 0.5).round();
            let expect_quarter = beats_since.rem_euclid(4.0);
            let got_quarter = (l.phase / quarter).round().rem_euclid(4.0);
            assert_eq!(got_quarter, expect_quarter, "at {t:.2} s");
            let omega = l.shared_omega.expect("a beat map shares its speed");
            assert!(
                (omega / (std::f64::consts::TAU / period) - 1.0).abs() < 0.02,
                "ω {omega}"
            );
        }
    }

    /// A beat announced never moves the leader where the input's clock is:
    /// the beats reach past it, so the segment holding it is known before.
    /// (Each beat used to be announced half a beat late, and the leader
    /// jumped by up to half a beat when it came.)
    #[test]
    fn a_new_beat_never_moves_the_leader_at_the_clock() {
        use crate::music::playback::ClockReading;
        let sr = 22_050;
        let (s, _) = clicks(100.0, 30.0, sr);
        let live = LiveBeats::new(sr, 4);
        let mut heard = 0usize;
        let mut checked = 0;
        for c in s.chunks(441) {
            let before = live.leader();
            live.hear(c);
            heard += c.len();
            let after = live.leader();
            let now = heard as f64 / f64::from(sr);
            if let (Some(b), Some(a)) = (before, after) {
                let read = |l: &crate::music::leader::MusicLeader| {
                    let r = l.at(
                        ClockReading {
                            position_s: now,
                            playing: true,
                        },
                        now,
                    );
                    r.cycle as f64 * std::f64::consts::TAU + r.phase
                };
                let moved = (read(&a) - read(&b)).abs();
                if now > 8.0 {
                    assert!(moved < 1e-9, "at {now:.2} s a new beat moved the leader by {moved} rad");
                    checked += 1;
                }
            }
        }
        assert!(checked > 1_000, "{checked} readings");
    }

    /// Silence and noise announce nothing wild: no beat in silence.
    #[test]
    fn silence_has_no_beats() {
        let beats = track(&vec![0.0; 22_050 * 10], 22_050, 256);
        assert!(beats.is_empty(), "{beats:?}");
    }
}
