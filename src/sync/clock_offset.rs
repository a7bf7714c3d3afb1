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
//! minimum delay. Here each direction is taken on its own: the way up of
//! every ping in a sliding window and the way down of every pong bound the
//! offset between them, and the offset is read off each direction's
//! shortest legs ([`OffsetEstimator::estimate`]). The drift of one crystal
//! against the other (ppm) is the offset of the window's later half against
//! its earlier half's, and carries the samples to the present.
//!
//! That holds for pings on the connection, each queued behind the states
//! ahead of it ([`PingPath::Stream`]). Pings as datagrams
//! (`protocol::datagram`, [`PingPath::Datagram`]) are each late on their
//! own, so each direction's shortest legs sit on the network's floor, and
//! the estimate fits the two floor lines, one slope between them, under
//! every sample of the window.
//!
//! Every participant also learns from its round trip how long to wait:
//! [`stale_limit`] and [`silence_limit`] grow with it, on the robots and on
//! the server alike.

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

    /// The local time halfway through the round.
    fn mid(&self) -> f64 {
        (self.sent + self.received) / 2.0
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
    /// The median round trip in the window, seconds: how old, typically,
    /// the news a round brings back is.
    pub typical_round_trip_s: f64,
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

/// The most round trip a limit grows by: a participant that reports a
/// longer one (by mistake or to have stale states counted) gets no more.
pub const MAX_ROUND_TRIP_FOR_LIMITS_S: f64 = 5.0;

/// How old a state or a mean may be and still count, for a participant
/// whose shortest round trip is `round_trip_s` (`None`: not measured, as
/// with a version-1 robot): `base_s` plus twice the round trip. A message
/// is as old as its way across, which the round trip bounds on a network
/// whose two ways are alike; twice it leaves room for the queues of a
/// jittery Wi-Fi. A fixed limit is wrong at both ends: on loopback a
/// second-old mean is a stall, not a delay, and at 1 000 ± 500 ms one way
/// every message is older than a second.
pub fn stale_limit(base_s: f64, round_trip_s: Option<f64>) -> f64 {
    base_s + 2.0 * limit_round_trip(round_trip_s)
}

/// How long without a message a participant still counts (the server) or
/// still follows the last mean (a robot): `base_s` plus half the round
/// trip. Behind a TCP stream one late packet holds back those after it, so
/// gaps between arrivals grow with the delays' spread, which grows with
/// their length.
pub fn silence_limit(base_s: f64, round_trip_s: Option<f64>) -> f64 {
    base_s + 0.5 * limit_round_trip(round_trip_s)
}

fn limit_round_trip(round_trip_s: Option<f64>) -> f64 {
    round_trip_s
        .filter(|r| r.is_finite() && *r > 0.0)
        .map_or(0.0, |r| r.min(MAX_ROUND_TRIP_FOR_LIMITS_S))
}

/// How pings and pongs travel between a participant and the server.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PingPath {
    /// On the connection, in order with the states and means: a ping waits
    /// behind every late message ahead of it (the paper's TCP, version 2).
    #[default]
    Stream,
    /// As datagrams beside the connection (UDP, as NTP and PTP do): each is
    /// lost or late on its own, never held behind the states, so the
    /// shortest legs sit on the network's floor.
    Datagram,
}

impl PingPath {
    /// Seconds between pings after the burst: [`PING_INTERVAL_S`] on the
    /// stream, [`DATAGRAM_PING_INTERVAL_S`] as datagrams.
    pub fn interval_s(self) -> f64 {
        match self {
            Self::Stream => PING_INTERVAL_S,
            Self::Datagram => DATAGRAM_PING_INTERVAL_S,
        }
    }
}

impl std::str::FromStr for PingPath {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "stream" => Ok(Self::Stream),
            "datagram" => Ok(Self::Datagram),
            other => Err(format!("unknown ping path `{other}` (expected stream or datagram)")),
        }
    }
}

impl std::fmt::Display for PingPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Stream => "stream",
            Self::Datagram => "datagram",
        })
    }
}

/// Pings a participant sends when it connects, 50 ms apart ([`BURST_INTERVAL_S`]).
pub const PING_BURST: usize = 6;
/// Seconds between the pings of a burst.
pub const BURST_INTERVAL_S: f64 = 0.05;
/// Seconds between pings after the burst. A ping is 30 bytes each way (600
/// bytes a second at this rate, beside 2.5 kB of states); more of them
/// bring each leg's shortest tenth nearer its floor. In the swarm lab (8
/// robots, 5 % loss, each stream in order, seeds 1–3, 60 s), at
/// 1 000 ± 500 ms five a second leave the group 8.6–13 ms RMS apart and
/// twenty a second 7.2–9.4 ms (the shortest legs alone with a least-squares
/// drift, at five a second: 59–78 ms); at 50 ± 25 ms with clocks 2 s apart
/// and 100 ppm, 2.3 ms and 1.1 ms.
pub const PING_INTERVAL_S: f64 = 0.05;

/// Seconds between datagram pings after the burst. The floor lines' error
/// goes as the jitter over the number of samples (not its square root), so
/// more pings pay directly: in the swarm lab at 1 000 ± 500 ms (8 robots,
/// 5 % loss, seeds 1–3, 60 s), twenty a second leave the group 5.5–8.4 ms
/// widest with the slope each way's own hull edge, fifty a second with the
/// joint floor lines 3.8–5.4 ms with clocks 2 s apart and 100 ppm (6.0–8.9
/// ms with clocks that start together, the spread of the draw). A uping is
/// 57 bytes and its upong 75 (85 and 103 with UDP's and IP's headers): 4.3
/// kB a second up and 5.2 kB down per robot.
pub const DATAGRAM_PING_INTERVAL_S: f64 = 0.02;

/// Before the drift is fitted, the offset comes from the samples of this
/// many last seconds.
const RECENT_S: f64 = 2.0;

/// The drift is fitted again this often (it moves with temperature, over
/// minutes).
const DRIFT_REFIT_S: f64 = 10.0;

/// After the burst, the estimate is made again at most this often (each
/// one reads the whole window; between them it is carried by its drift).
const REFRESH_S: f64 = 1.0;

/// Estimates θ(t) = server − local from a sliding window of ping samples,
/// and keeps the latest estimate ([`OffsetEstimator::latest`]).
#[derive(Debug, Clone)]
pub struct OffsetEstimator {
    samples: VecDeque<PingSample>,
    latest: Option<OffsetEstimate>,
    /// Since a switch of path, the other path's estimate stands
    /// ([`OffsetEstimator::switch_path`]).
    held: bool,
    /// The drift last fitted (s/s) and the local time it was fitted.
    drift: Option<(f64, f64)>,
    /// Samples older than this (by local receive time) are dropped.
    pub window_s: f64,
    /// The drift is fitted once the samples span this long.
    pub min_span_s: f64,
    /// How the samples travelled: behind a stream's queue (each leg read
    /// off the shortest tenth) or as datagrams (each leg's floor, fitted
    /// as the lower hull).
    pub path: PingPath,
}

impl Default for OffsetEstimator {
    fn default() -> Self {
        Self {
            samples: VecDeque::new(),
            latest: None,
            held: false,
            drift: None,
            window_s: 60.0,
            min_span_s: 10.0,
            path: PingPath::Stream,
        }
    }
}

impl OffsetEstimator {
    /// An estimator for samples that travel by `path`.
    pub fn over(path: PingPath) -> Self {
        Self {
            path,
            ..Self::default()
        }
    }

    /// Goes on with samples that travel by `path`: those of the other path
    /// are dropped (a window mixing both would read the stream's queue as
    /// the floor). The latest estimate stands, carried along its drift,
    /// until the new path's is as sure (a burst's worth of samples, and an
    /// uncertainty no wider than the old one's plus what the drift could
    /// have moved since) or its window spans `min_span_s`: one sample over a
    /// jittery network can be hundreds of milliseconds off, and a clock
    /// that jumps by that moves the robot.
    pub fn switch_path(&mut self, path: PingPath) {
        if self.path != path {
            self.path = path;
            self.samples.clear();
            self.drift = None;
            self.held = self.latest.is_some();
        }
    }

    /// Whether `candidate`, made from the new path's samples, may replace
    /// the estimate held since a switch.
    fn may_replace_held(&self, candidate: &OffsetEstimate) -> bool {
        let Some(held) = self.latest else { return true };
        let span = match (self.samples.front(), self.samples.back()) {
            (Some(a), Some(b)) => b.received - a.received,
            _ => 0.0,
        };
        span >= self.min_span_s
            || (self.samples.len() >= PING_BURST
                && candidate.uncertainty_s <= held.uncertainty_s + MAX_DRIFT * (candidate.at - held.at).abs())
    }

    /// Adds a sample; an implausible one (non-finite, negative round trip,
    /// a minute or more) is ignored and `false` returned.
    pub fn add(&mut self, sample: PingSample) -> bool {
        if !sample.is_plausible() {
            return false;
        }
        // A local clock stepped backwards leaves samples from "the future":
        // they say nothing about the clock as it is now.
        if self.samples.back().is_some_and(|s| s.received > sample.received) {
            self.samples.retain(|s| s.received <= sample.received);
            self.latest = None;
            self.drift = None;
            self.held = false;
        }
        self.samples.push_back(sample);
        while self
            .samples
            .front()
            .is_some_and(|s| s.received < sample.received - self.window_s)
        {
            self.samples.pop_front();
        }
        let due = self.held
            || self
                .latest
                .is_none_or(|e| self.samples.len() <= PING_BURST || !(sample.received - e.at < REFRESH_S));
        if !due {
            return true;
        }
        let candidate = if self.path == PingPath::Datagram {
            self.floor_estimate(sample.received)
        } else {
            // The drift changes slowly: fitted again every DRIFT_REFIT_S.
            let slope = match self.drift {
                Some((slope, at)) if sample.received - at < DRIFT_REFIT_S => slope,
                _ => {
                    let slope = self.drift_fit();
                    self.drift = Some((slope, sample.received));
                    slope
                }
            };
            self.estimate_along(sample.received, slope)
        };
        if let Some(c) = candidate {
            if !self.held || self.may_replace_held(&c) {
                self.latest = Some(c);
                self.held = false;
            }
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

    /// The median round trip of the window (0 when it is empty).
    fn median_round_trip(&self) -> f64 {
        let mut rts: Vec<f64> = self.samples.iter().map(PingSample::round_trip).collect();
        if rts.is_empty() {
            return 0.0;
        }
        let k = rts.len() / 2;
        rts.select_nth_unstable_by(k, f64::total_cmp);
        rts[k]
    }

    /// The estimate at local time `at`, or `None` before the first sample.
    pub fn estimate(&self, at: f64) -> Option<OffsetEstimate> {
        match self.path {
            PingPath::Stream => self.estimate_along(at, self.drift_fit()),
            PingPath::Datagram => self.floor_estimate(at),
        }
    }

    /// θ at `at` from datagram samples, whose every leg is late on its own
    /// (no queue holds one behind another), so that each direction's
    /// shortest legs lie on the network's floor. With θ(t) = θ₀ + ε·t, the
    /// way up s − t₁ = θ(t) + delay lies on or above the line θ(t) + (the
    /// floor up), and the way down t₄ − s on or above −θ(t) + (the floor
    /// down): [`floor_lines`] finds the two lines, one slope between them,
    /// that lie highest under every point (a linear programme, as Moon,
    /// Skelly and Towsley fit clock skew from one-way delays). Half their
    /// difference at `at` is θ, with the two floors alike; every sample of
    /// the window speaks, not the one shortest. Until the window spans
    /// `min_span_s`, no slope.
    fn floor_estimate(&self, at: f64) -> Option<OffsetEstimate> {
        let last = self.samples.back()?;
        let first = self.samples.front()?;
        let ups: Vec<(f64, f64)> = self.samples.iter().map(|s| (s.sent, s.server - s.sent)).collect();
        let downs: Vec<(f64, f64)> = self
            .samples
            .iter()
            .map(|s| (s.received, s.received - s.server))
            .collect();
        let span = last.received - first.received;
        let fitted = span >= self.min_span_s;
        let lines = floor_lines(&ups, &downs, at, fitted)?;
        let unknown_drift = if fitted { 0.0 } else { MAX_DRIFT * span };
        Some(OffsetEstimate {
            at,
            offset_s: (lines.up - lines.down) / 2.0,
            uncertainty_s: ((lines.up + lines.down) / 2.0).max(0.0) + unknown_drift,
            drift_ppm: lines.slope * 1e6,
            round_trip_s: self
                .samples
                .iter()
                .map(PingSample::round_trip)
                .fold(f64::INFINITY, f64::min),
            last_round_trip_s: last.round_trip(),
            typical_round_trip_s: self.median_round_trip(),
        })
    }

    /// The drift (s/s): the offset of the window's later half against its
    /// earlier half's, once they stand far enough apart; else 0.
    fn drift_fit(&self) -> f64 {
        let (Some(first), Some(last)) = (self.samples.front(), self.samples.back()) else {
            return 0.0;
        };
        let span = last.received - first.received;
        if span < self.min_span_s {
            return 0.0;
        }
        let split = first.received + span / 2.0;
        let early = self.floor(|s| s.received < split, 0.0, None);
        let late = self.floor(|s| s.received >= split, 0.0, None);
        match (early, late) {
            (Some(a), Some(b)) if b.at - a.at >= self.min_span_s / 4.0 => {
                ((b.offset - a.offset) / (b.at - a.at)).clamp(-MAX_DRIFT, MAX_DRIFT)
            }
            _ => 0.0,
        }
    }

    /// The estimate at `at` with the samples carried along `slope`.
    fn estimate_along(&self, at: f64, slope: f64) -> Option<OffsetEstimate> {
        let last = self.samples.back()?;
        let first = self.samples.front()?;
        let best_rt = self
            .samples
            .iter()
            .map(PingSample::round_trip)
            .fold(f64::INFINITY, f64::min);
        let unknown_drift = |from: f64| {
            if slope == 0.0 {
                MAX_DRIFT * (last.received - from)
            } else {
                0.0
            }
        };
        let whole = self.floor(|_| true, slope, Some(at))?;
        // Until the drift is known, the last seconds may speak instead (a
        // drift cannot have moved them far): whichever bound is smaller.
        let recent_from = (last.received - RECENT_S).max(first.received);
        let recent = (slope == 0.0)
            .then(|| self.floor(|s| s.received >= recent_from, 0.0, Some(at)))
            .flatten();
        let (legs, from) = match recent {
            Some(r) if r.bound + unknown_drift(recent_from) < whole.bound + unknown_drift(first.received) => {
                (r, recent_from)
            }
            _ => (whole, first.received),
        };
        Some(OffsetEstimate {
            at,
            offset_s: legs.offset,
            uncertainty_s: legs.bound + unknown_drift(from),
            drift_ppm: slope * 1e6,
            round_trip_s: best_rt,
            last_round_trip_s: last.round_trip(),
            typical_round_trip_s: self.median_round_trip(),
        })
    }

    /// θ from the samples that `keep` selects, each carried along `slope` to
    /// `at` (or, with `None`, to their mean time, which is returned).
    ///
    /// A ping's apparent way up, s − t₁, is θ plus its true delay, and the
    /// way down, t₄ − s, its delay minus θ. Delays are never negative, so
    /// θ lies between −(shortest way down) and +(shortest way up): a hard
    /// bracket, half as wide as the two shortest legs together. Within it,
    /// θ is read off the mean of each direction's shortest tenth, not off
    /// the two shortest alone: on a Wi-Fi whose every packet jitters by
    /// hundreds of milliseconds behind a TCP stream (a late packet holds
    /// back those after it), the shortest leg is a rare event whose depth
    /// scatters by tens of milliseconds from window to window, while the
    /// shortest tenths of two equally loaded directions agree within a few.
    /// Where the legs sit on their floors with rare spikes, the shortest
    /// tenth is the floor. Where one direction queues and the other does
    /// not, the tenths disagree and the bracket, which the shortest legs
    /// make tight there, holds θ.
    fn floor(&self, keep: impl Fn(&PingSample) -> bool, slope: f64, at: Option<f64>) -> Option<Floor> {
        let kept = || self.samples.iter().filter(|s| keep(s));
        let n = kept().count();
        if n == 0 {
            return None;
        }
        let at = at.unwrap_or_else(|| kept().map(PingSample::mid).sum::<f64>() / n as f64);
        let mut ups: Vec<f64> = kept().map(|s| s.server - s.sent + slope * (at - s.mid())).collect();
        let mut downs: Vec<f64> = kept().map(|s| s.received - s.server - slope * (at - s.mid())).collect();
        let (up_min, up_typical) = shortest_tenth(&mut ups);
        let (down_min, down_typical) = shortest_tenth(&mut downs);
        Some(Floor {
            at,
            offset: ((up_typical - down_typical) / 2.0).clamp(-down_min, up_min.max(-down_min)),
            bound: ((up_min + down_min) / 2.0).max(0.0),
        })
    }
}

/// θ read from a set of samples ([`OffsetEstimator::floor`]).
#[derive(Debug, Clone, Copy)]
struct Floor {
    /// The local time θ stands for.
    at: f64,
    offset: f64,
    /// Half the width of the hard bracket: the most θ can be off.
    bound: f64,
}

/// The floor lines [`floor_lines`] finds, read at its `at`.
#[derive(Debug, Clone, Copy)]
struct FloorLines {
    /// The floor up, θ(at) + (the shortest delay up).
    up: f64,
    /// The floor down, −θ(at) + (the shortest delay down).
    down: f64,
    /// dθ/dt, s/s.
    slope: f64,
}

/// The crystals of two ordinary computers are within ±100 ppm of each
/// other (the prior the fitted slope is weighed against).
const TYPICAL_DRIFT: f64 = 100e-6;

/// The two floor lines with one slope ε: up `a_u + ε·(t − at)` under every
/// way up `(t, leg)` in `ups`, down `a_d − ε·(t − at)` under every way down,
/// the pair that lies highest (a_u + a_d the largest). For each ε the
/// highest lines are the lowest points carried along it, so the sum is the
/// minimum of lines in ε, concave, and a ternary search over ±250 ppm finds
/// its top. That top is as sharp as the floor is well sampled: the slope
/// can be off by about twice the gap the shortest legs leave above the
/// floor (the legs' spread over their number, each way) over the window,
/// hundreds of ppm in a window's first seconds at ±500 ms. So it is weighed
/// against the crystals' ±100 ppm (shrunk by prior/(prior + its own
/// variance)), and carried only where `fit_slope`.
fn floor_lines(ups: &[(f64, f64)], downs: &[(f64, f64)], at: f64, fit_slope: bool) -> Option<FloorLines> {
    if ups.is_empty() || downs.is_empty() {
        return None;
    }
    let floors = |eps: f64| {
        let up = ups.iter().map(|p| p.1 - eps * (p.0 - at)).fold(f64::INFINITY, f64::min);
        let down = downs
            .iter()
            .map(|p| p.1 + eps * (p.0 - at))
            .fold(f64::INFINITY, f64::min);
        (up, down)
    };
    let mut slope = 0.0;
    if fit_slope {
        let (mut lo, mut hi) = (-MAX_DRIFT, MAX_DRIFT);
        // 40 thirds leave the bracket at 250 ppm · (2/3)⁴⁰, under 0.1 ppb.
        for _ in 0..40 {
            let m1 = lo + (hi - lo) / 3.0;
            let m2 = hi - (hi - lo) / 3.0;
            let (u1, d1) = floors(m1);
            let (u2, d2) = floors(m2);
            if u1 + d1 < u2 + d2 {
                lo = m1;
            } else {
                hi = m2;
            }
        }
        let times = || ups.iter().chain(downs).map(|p| p.0);
        let span = times().fold(f64::NEG_INFINITY, f64::max) - times().fold(f64::INFINITY, f64::min);
        let gap = (floor_gap(ups) + floor_gap(downs)) / 2.0;
        let sigma = 2.0 * gap / span.max(1e-9);
        let prior = TYPICAL_DRIFT * TYPICAL_DRIFT;
        slope = (lo + hi) / 2.0 * prior / (prior + sigma * sigma);
    }
    let (up, down) = floors(slope);
    Some(FloorLines { up, down, slope })
}

/// How far above the floor the shortest of `legs` is expected to lie: the
/// legs' spread (twice the median's height over the shortest, the width
/// of a uniform jitter) over their number.
fn floor_gap(legs: &[(f64, f64)]) -> f64 {
    let mut l: Vec<f64> = legs.iter().map(|p| p.1).collect();
    if l.is_empty() {
        return 0.0;
    }
    let k = l.len() / 2;
    l.select_nth_unstable_by(k, f64::total_cmp);
    let median = l[k];
    let min = l.iter().copied().fold(f64::INFINITY, f64::min);
    2.0 * (median - min) / l.len() as f64
}

/// The smallest of `legs` and the mean of their shortest tenth (reorders
/// them).
fn shortest_tenth(legs: &mut [f64]) -> (f64, f64) {
    let k = legs.len().div_ceil(10);
    let min = legs.iter().copied().fold(f64::INFINITY, f64::min);
    if k == 0 {
        return (min, min);
    }
    legs.select_nth_unstable_by(k - 1, f64::total_cmp);
    (min, legs[..k].iter().sum::<f64>() / k as f64)
}

/// The fastest two clocks of ordinary computers drift apart: their
/// crystals are specified within ±100 ppm; a fitted rate beyond ±250 ppm is
/// the network's noise, not a clock.
const MAX_DRIFT: f64 = 250e-6;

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

    /// 1 000 ± 500 ms each way as datagrams (each leg late on its own), 50
    /// pings a second for a minute, the server's clock 3 s ahead and
    /// 100 ppm fast: the floor lines hold the offset within 2 ms and the
    /// drift within 50 ppm on every seed, where the stream's reading (each
    /// way's shortest tenth) of the same samples is several times further off.
    #[test]
    fn datagram_legs_are_read_off_their_floor_lines() {
        let (mut worst_floor, mut worst_tenth, mut worst_ppm): (f64, f64, f64) = (0.0, 0.0, 0.0);
        for seed in 1..=4 {
            let mut rng = Rng::new(seed);
            let mut floor = OffsetEstimator::over(PingPath::Datagram);
            let mut tenth = OffsetEstimator::over(PingPath::Stream);
            for k in 0..3000 {
                let t = 100.0 + 0.02 * f64::from(k);
                let s = ping(t, 3.0, 100.0, 1.0 + rng.symmetric(0.5), 1.0 + rng.symmetric(0.5));
                floor.add(s);
                tenth.add(s);
            }
            let at = 162.0;
            let truth = 3.0 + 100e-6 * at;
            let f = floor.estimate(at).expect("estimate");
            let t = tenth.estimate(at).expect("estimate");
            worst_floor = worst_floor.max((f.offset_s - truth).abs());
            worst_tenth = worst_tenth.max((t.offset_s - truth).abs());
            worst_ppm = worst_ppm.max((f.drift_ppm - 100.0).abs());
            // The estimate kept as samples come matches one made at once.
            let kept = floor.latest().expect("kept");
            assert!((kept.offset_at(at) - f.offset_s).abs() < 2e-3);
        }
        eprintln!(
            "datagram legs: floor lines {:.2} ms off (drift {:.0} ppm off), shortest tenths {:.2} ms off",
            worst_floor * 1e3,
            worst_ppm,
            worst_tenth * 1e3
        );
        assert!(worst_floor < 2e-3, "{worst_floor} s off");
        assert!(worst_ppm < 50.0, "drift {worst_ppm} ppm off");
        assert!(worst_tenth > 3.0 * worst_floor, "the tenth did as well: {worst_tenth}");
    }

    /// A participant that finds the server's datagram port goes over to
    /// it: the stream's samples (late behind their queue) leave the
    /// window, and its estimate stands until the first datagram sample.
    #[test]
    fn switching_path_drops_the_other_path_s_samples_and_keeps_the_estimate() {
        let mut e = OffsetEstimator::default();
        for k in 0..20 {
            // Each stream leg 300 ms late up, on time down: 150 ms off.
            e.add(ping(10.0 + 0.05 * f64::from(k), 2.0, 0.0, 0.301, 0.001));
        }
        let before = e.latest().expect("an estimate");
        assert!((before.offset_s - 2.15).abs() < 1e-9, "{}", before.offset_s);
        e.switch_path(PingPath::Datagram);
        assert!(e.is_empty());
        assert_eq!(e.latest(), Some(before));
        // A burst's worth of samples, each far surer than the stream's
        // (1 ms legs, where the stream's shortest were 301 and 1 ms): the
        // held estimate stands until the burst is in, then goes.
        for k in 0..PING_BURST {
            e.add(ping(12.0 + 0.02 * k as f64, 2.0, 0.0, 0.001, 0.001));
            let now = e.latest().expect("an estimate");
            if k + 1 < PING_BURST {
                assert_eq!(now, before, "replaced after {} samples", k + 1);
            } else {
                assert!((now.offset_s - 2.0).abs() < 1e-9, "{}", now.offset_s);
            }
        }
        assert_eq!(e.len(), PING_BURST);
        // Switching to the path it is on keeps everything.
        e.switch_path(PingPath::Datagram);
        assert_eq!(e.len(), PING_BURST);
        // Samples less sure than the held estimate (2 s legs, one way
        // 1 s late) never replace it before the window spans min_span_s.
        e.switch_path(PingPath::Stream);
        let held = e.latest().expect("held");
        for k in 0..200 {
            e.add(ping(20.0 + 0.05 * f64::from(k), 2.0, 0.0, 2.0, 1.0));
        }
        assert_eq!(e.latest(), Some(held), "9.95 s of worse samples replaced it");
        e.add(ping(30.1, 2.0, 0.0, 2.0, 1.0));
        assert_ne!(e.latest(), Some(held), "the window spans 10 s: the new path's estimate");
    }

    /// Short legs (1–3 ms, a LAN) as datagrams: the slope is sharp, the
    /// prior does not hold it back, and the drift is found as on the
    /// stream. Before the window spans `min_span_s` there is no slope.
    #[test]
    fn datagram_floor_lines_follow_a_drift_on_a_lan() {
        let mut rng = Rng::new(9);
        let mut e = OffsetEstimator::over(PingPath::Datagram);
        let mut feed = |e: &mut OffsetEstimator, pings: std::ops::Range<u32>| {
            for k in pings {
                let t = 1.0e6 + 0.02 * f64::from(k);
                let (up, down) = (0.001 + 0.002 * rng.unit(), 0.001 + 0.002 * rng.unit());
                e.add(ping(t, -0.5, 100.0, up, down));
            }
        };
        feed(&mut e, 0..500);
        let early = e.estimate(1.0e6 + 10.0).expect("estimate");
        assert_eq!(early.drift_ppm, 0.0, "no slope over 10 s less a ping");
        feed(&mut e, 500..3000);
        let at = 1.0e6 + 65.0;
        let est = e.estimate(at).expect("estimate");
        let truth = -0.5 + 100e-6 * at;
        assert!((est.drift_ppm - 100.0).abs() < 2.0, "drift {} ppm", est.drift_ppm);
        assert!(
            (est.offset_s - truth).abs() < 2e-4,
            "offset {} against {truth}",
            est.offset_s
        );
        assert!(est.uncertainty_s < 2e-3, "± {}", est.uncertainty_s);
        // The median round trip is about the legs' 4 ms.
        assert!(
            (est.typical_round_trip_s - 0.004).abs() < 5e-4,
            "{}",
            est.typical_round_trip_s
        );
    }

    /// 1 000 ± 500 ms each way behind TCP streams that carry 50 messages a
    /// second: a ping waits for every message ahead of it, so each leg is
    /// the latest of the arrivals before it and the shortest is a rare
    /// event. The shortest tenths hold the offset within 20 ms (10 ms of
    /// it with no drift fitted; the rest is the drift's noise, under its
    /// ±250 ppm cap over the half-minute it carries) where the two shortest
    /// legs alone are twice as far off.
    #[test]
    fn legs_held_back_by_a_jittery_stream_are_read_by_their_shortest_tenth() {
        let mut worst_tenth: f64 = 0.0;
        let mut worst_shortest: f64 = 0.0;
        for seed in 1..=4 {
            let mut rng = Rng::new(seed);
            // A stream's arrival: the latest of its last 50 messages' own.
            let held = |rng: &mut Rng| {
                (0..50)
                    .map(|k| 1.0 + rng.symmetric(0.5) - f64::from(k) * 0.02)
                    .fold(f64::NEG_INFINITY, f64::max)
            };
            let mut e = OffsetEstimator::default();
            let mut shortest = (f64::INFINITY, f64::INFINITY);
            for k in 0..1200 {
                let t = 100.0 + 0.05 * f64::from(k);
                let (up, down) = (held(&mut rng), held(&mut rng));
                let s = ping(t, 3.0, 0.0, up, down);
                shortest = (shortest.0.min(s.server - s.sent), shortest.1.min(s.received - s.server));
                e.add(s);
            }
            let est = e.estimate(160.0).expect("estimate");
            worst_tenth = worst_tenth.max((est.offset_s - 3.0).abs());
            worst_shortest = worst_shortest.max(((shortest.0 - shortest.1) / 2.0 - 3.0).abs());
        }
        eprintln!(
            "held-back legs: shortest tenths {:.2} ms off, shortest legs {:.2} ms off",
            worst_tenth * 1e3,
            worst_shortest * 1e3
        );
        assert!(worst_tenth < 0.02, "{worst_tenth} s off");
        assert!(
            worst_shortest > 1.5 * worst_tenth,
            "the shortest legs did as well: {worst_shortest}"
        );
    }

    #[test]
    fn the_limits_grow_with_the_round_trip_and_no_further_than_the_cap() {
        assert_eq!(stale_limit(1.0, None), 1.0);
        assert_eq!(silence_limit(0.25, None), 0.25);
        assert!((stale_limit(1.0, Some(0.2)) - 1.4).abs() < 1e-12);
        assert!((silence_limit(0.25, Some(0.2)) - 0.35).abs() < 1e-12);
        let capped = 1.0 + 2.0 * MAX_ROUND_TRIP_FOR_LIMITS_S;
        assert!((stale_limit(1.0, Some(1e9)) - capped).abs() < 1e-12);
        for bad in [f64::NAN, f64::INFINITY, -1.0, 0.0] {
            assert_eq!(stale_limit(1.0, Some(bad)), 1.0, "{bad}");
        }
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
