//! The offset between a participant's clock and the server's, measured
//! inside the protocol with `ping`/`pong` (NTP's four timestamps, the server
//! answering at once so its two coincide), so that a show needs no NTP.
//!
//! A ping sent at local time t₁, answered with the server's time s and
//! received at local t₄, says: the server's clock read s somewhere inside
//! [t₁, t₄] of ours, so the offset θ = server − local is s − (t₁ + t₄)/2
//! within ±(t₄ − t₁)/2, exactly when the two legs took equally long. Queues
//! on a Wi-Fi make the legs unequal; the sample with the shortest round trip
//! has the least room for asymmetry, which is why NTP and PTP filter on the
//! minimum delay. Here the drift of one crystal against the other (ppm)
//! is the slope of a line through the samples of a sliding window (least
//! squares, each sample weighed by how close its round trip is to the
//! shortest: 1/(excess + δ)², δ a quarter of the shortest and at least half
//! a millisecond, so that a few good samples share the say); the offset is
//! then read off the shortest way up and the shortest way down, each taken
//! over the whole window and carried along the drift, which come nearer to
//! the network's floor than any one round trip does.

use std::collections::VecDeque;

/// One ping's round: local send time, the server's time, local receive time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PingSample {
    /// t₁: local clock when the ping left.
    pub sent: f64,
    /// s: the server's clock when it answered.
    pub server: f64,
    /// t₄: local clock when the pong arrived.
    pub received: f64,
}

impl PingSample {
    /// The round trip t₄ − t₁.
    pub fn round_trip(&self) -> f64 {
        self.received - self.sent
    }

    /// The offset server − local this sample says, s − (t₁ + t₄)/2.
    pub fn offset(&self) -> f64 {
        self.server - (self.sent + self.received) / 2.0
    }

    fn is_plausible(&self) -> bool {
        let rt = self.round_trip();
        self.sent.is_finite() && self.server.is_finite() && self.received.is_finite() && (0.0..60.0).contains(&rt)
    }
}

/// What the estimator says at a local time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetEstimate {
    /// The local time it was made for.
    pub at: f64,
    /// θ at `at`: add it to a local time to get the server's.
    pub offset_s: f64,
    /// ± seconds: half the sum of the two shortest legs (the most the two
    /// floors can differ by), plus the scatter of the best samples about
    /// the line.
    pub uncertainty_s: f64,
    /// The rate of the offset, parts per million (the server's clock runs
    /// this much faster than ours); 0 until the window spans `min_span_s`.
    pub drift_ppm: f64,
    /// The shortest round trip in the window, seconds.
    pub round_trip_s: f64,
    /// The latest round trip, seconds.
    pub last_round_trip_s: f64,
}

impl OffsetEstimate {
    /// θ at local time `t`, carried along the drift.
    pub fn offset_at(&self, t: f64) -> f64 {
        self.offset_s + self.drift_ppm * 1e-6 * (t - self.at)
    }

    /// Local time `t` on the server's clock.
    pub fn server_time(&self, t: f64) -> f64 {
        t + self.offset_at(t)
    }
}

/// Pings a participant sends when it connects, 50 ms apart ([`BURST_INTERVAL_S`]).
pub const PING_BURST: usize = 6;
/// Seconds between the pings of a burst.
pub const BURST_INTERVAL_S: f64 = 0.05;
/// Seconds between pings after the burst. A ping is 30 bytes each way; more
/// of them bring each leg's shortest nearer its floor: in the swarm lab at
/// 50 ± 25 ms (each stream in order), one a second costs the group 2.8 ms
/// RMS of spread, five a second 1.8 ms, twenty 1.1 ms (with the estimate
/// remade at every pong).
pub const PING_INTERVAL_S: f64 = 0.2;

/// Before the drift is fitted, the offset comes from the samples of this
/// many last seconds.
const RECENT_S: f64 = 2.0;

/// After the burst, the estimate is made again at most this often (each
/// one reads the whole window; between them it is carried by its drift).
const REFRESH_S: f64 = 1.0;

/// Estimates θ(t) = server − local from a sliding window of ping samples,
/// and keeps the latest estimate ([`OffsetEstimator::latest`]).
#[derive(Debug, Clone)]
pub struct OffsetEstimator {
    samples: VecDeque<PingSample>,
    latest: Option<OffsetEstimate>,
    /// Samples older than this (by local receive time) are dropped.
    pub window_s: f64,
    /// The drift is fitted once the samples span this long.
    pub min_span_s: f64,
}

impl Default for OffsetEstimator {
    fn default() -> Self {
        Self {
            samples: VecDeque::new(),
            latest: None,
            window_s: 60.0,
            min_span_s: 10.0,
        }
    }
}

impl OffsetEstimator {
    /// Adds a sample; an implausible one (non-finite, negative round trip,
    /// a minute or more) is ignored and `false` returned.
    pub fn add(&mut self, sample: PingSample) -> bool {
        if !sample.is_plausible() {
            return false;
        }
        // A local clock stepped backwards leaves samples from "the future":
        // they say nothing about the clock as it is now.
        let before = self.samples.len();
        self.samples.retain(|s| s.received <= sample.received);
        if self.samples.len() < before {
            self.latest = None;
        }
        self.samples.push_back(sample);
        while self
            .samples
            .front()
            .is_some_and(|s| s.received < sample.received - self.window_s)
        {
            self.samples.pop_front();
        }
        let due = self
            .latest
            .is_none_or(|e| self.samples.len() <= PING_BURST || !(sample.received - e.at < REFRESH_S));
        if due {
            self.latest = self.estimate(sample.received);
        }
        true
    }

    /// The estimate as of the latest sample that refreshed it (at most
    /// [`REFRESH_S`] old), or `None` before the first sample.
    pub fn latest(&self) -> Option<OffsetEstimate> {
        self.latest
    }

    /// How many samples the window holds.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether the window is empty.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The estimate at local time `at`, or `None` before the first sample.
    pub fn estimate(&self, at: f64) -> Option<OffsetEstimate> {
        let last = self.samples.back()?;
        let first = self.samples.front()?;
        let best_rt = self
            .samples
            .iter()
            .map(PingSample::round_trip)
            .fold(f64::INFINITY, f64::min);
        let delta = (best_rt / 4.0).max(0.5e-3);
        let weight = |s: &PingSample| 1.0 / (s.round_trip() - best_rt + delta).powi(2);
        let (mut sw, mut st, mut so) = (0.0, 0.0, 0.0);
        for s in &self.samples {
            let w = weight(s);
            sw += w;
            st += w * s.received;
            so += w * s.offset();
        }
        let (t_mean, o_mean) = (st / sw, so / sw);
        let mut slope = 0.0;
        if last.received - first.received >= self.min_span_s && self.samples.len() >= 3 {
            let (mut stt, mut sto) = (0.0, 0.0);
            for s in &self.samples {
                let w = weight(s);
                stt += w * (s.received - t_mean).powi(2);
                sto += w * (s.received - t_mean) * (s.offset() - o_mean);
            }
            // Weights bunched in one instant say nothing of a rate.
            if stt / sw >= (self.min_span_s / 4.0).powi(2) {
                slope = sto / stt;
            }
        }
        // The offset itself from each direction's shortest leg: a ping's
        // apparent way up, s − t₁, is θ plus its true delay, and the way
        // down, t₄ − s, its delay minus θ. The smallest of each (carried to
        // `at` along the drift) come closest to the two floors, which a
        // network's queues only ever add to; with equal floors their half
        // difference is θ, and their half sum bounds the error. Legs that
        // jitter apart in the same ping no longer spoil each other.
        // Until the drift is known, only the last seconds speak for the
        // offset: older samples would pull it back by the drift × their age.
        let fitted = slope != 0.0;
        let recent = last.received - RECENT_S;
        let (mut up, mut down) = (f64::INFINITY, f64::INFINITY);
        for s in self.samples.iter().filter(|s| fitted || s.received >= recent) {
            let carried = slope * (at - (s.sent + s.received) / 2.0);
            up = up.min(s.server - s.sent + carried);
            down = down.min(s.received - s.server - carried);
        }
        let offset = (up - down) / 2.0;
        let line = |t: f64| offset + slope * (t - at);
        let scatter = (self
            .samples
            .iter()
            .map(|s| weight(s) * (s.offset() - line(s.received)).powi(2))
            .sum::<f64>()
            / sw)
            .sqrt();
        Some(OffsetEstimate {
            at,
            offset_s: offset,
            uncertainty_s: ((up + down) / 2.0).max(0.0) + scatter,
            drift_ppm: slope * 1e6,
            round_trip_s: best_rt,
            last_round_trip_s: last.round_trip(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::swarm::Rng;

    /// A server clock `offset` ahead and `ppm` fast; legs of `up`/`down`.
    fn ping(t: f64, offset: f64, ppm: f64, up: f64, down: f64) -> PingSample {
        let server_at = |local: f64| local + offset + ppm * 1e-6 * local;
        PingSample {
            sent: t,
            server: server_at(t + up),
            received: t + up + down,
        }
    }

    #[test]
    fn a_symmetric_round_trip_gives_the_offset_exactly() {
        let mut e = OffsetEstimator::default();
        assert!(e.estimate(0.0).is_none());
        e.add(ping(1000.0, 1.75, 0.0, 0.004, 0.004));
        let est = e.estimate(1000.008).expect("an estimate");
        assert!((est.offset_s - 1.75).abs() < 1e-12);
        assert!((est.round_trip_s - 0.008).abs() < 1e-12);
        assert!((est.uncertainty_s - 0.004).abs() < 1e-12);
        assert_eq!(est.drift_ppm, 0.0);
    }

    /// Wi-Fi queues: each leg 2 ms plus up to 300 ms of one-sided queueing,
    /// pings every 0.5 s. The shortest round trips carry the truth: the
    /// offset within a millisecond though the average sample is 47 ms off.
    #[test]
    fn the_shortest_round_trips_see_through_asymmetric_queues() {
        let mut rng = Rng::new(11);
        let mut e = OffsetEstimator::default();
        let mut mean_error = 0.0;
        let mut n = 0.0;
        for k in 0..120 {
            let t = 5000.0 + 0.5 * f64::from(k);
            let up = 0.002 + 0.3 * rng.unit().powi(3);
            let down = 0.002 + 0.3 * rng.unit().powi(3);
            let s = ping(t, -2.0, 0.0, up, down);
            mean_error += (s.offset() + 2.0).abs();
            n += 1.0;
            e.add(s);
        }
        let est = e.estimate(5060.0).expect("estimate");
        eprintln!(
            "queues: mean sample error {:.1} ms, estimate off by {:.3} ms",
            mean_error / n * 1e3,
            (est.offset_s + 2.0) * 1e3
        );
        assert!(mean_error / n > 0.01, "the samples are noisy: {}", mean_error / n);
        assert!((est.offset_s + 2.0).abs() < 1e-3, "offset {}", est.offset_s);
        assert!(est.uncertainty_s < 0.01, "uncertainty {}", est.uncertainty_s);
    }

    /// A server clock 100 ppm fast, legs of 1–3 ms: the drift is found
    /// and carries the offset past the last ping.
    #[test]
    fn the_drift_is_followed() {
        let mut rng = Rng::new(5);
        let mut e = OffsetEstimator::default();
        for k in 0..60 {
            let t = 1.0e6 + f64::from(k);
            e.add(ping(
                t,
                0.5,
                100.0,
                0.001 + 0.002 * rng.unit(),
                0.001 + 0.002 * rng.unit(),
            ));
        }
        let at = 1.0e6 + 65.0;
        let est = e.estimate(at).expect("estimate");
        let truth = 0.5 + 100e-6 * at;
        eprintln!(
            "drift: {:.1} ppm, offset off by {:.3} ms",
            est.drift_ppm,
            (est.offset_s - truth) * 1e3
        );
        assert!((est.drift_ppm - 100.0).abs() < 10.0, "drift {} ppm", est.drift_ppm);
        assert!(
            (est.offset_s - truth).abs() < 1e-3,
            "offset {} against {truth}",
            est.offset_s
        );
    }

    #[test]
    fn implausible_samples_and_a_clock_stepped_back_are_handled() {
        let mut e = OffsetEstimator::default();
        assert!(!e.add(PingSample {
            sent: 10.0,
            server: f64::NAN,
            received: 10.1
        }));
        assert!(!e.add(PingSample {
            sent: 10.0,
            server: 5.0,
            received: 9.0
        }));
        assert!(!e.add(PingSample {
            sent: 10.0,
            server: 5.0,
            received: 100.0
        }));
        assert!(e.is_empty());
        e.add(ping(100.0, 1.0, 0.0, 0.01, 0.01));
        e.add(ping(101.0, 1.0, 0.0, 0.01, 0.01));
        // The local clock jumps back 50 s: the old samples go.
        e.add(ping(51.0, 51.0, 0.0, 0.01, 0.01));
        assert_eq!(e.len(), 1);
        let est = e.estimate(51.02).expect("estimate");
        assert!((est.offset_s - 51.0).abs() < 1e-9);
    }

    #[test]
    fn old_samples_leave_the_window() {
        let mut e = OffsetEstimator::default();
        for k in 0..200 {
            e.add(ping(f64::from(k), 0.0, 0.0, 0.001, 0.001));
        }
        assert!(e.len() <= 62, "{} samples", e.len());
    }
}
