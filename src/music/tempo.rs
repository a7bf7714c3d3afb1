//! The beat map of a recording: an onset envelope (spectral flux,
//! [`spectrum`]), the tempo from a comb over the envelope's autocorrelation
//! with a broad prior around 120 BPM, the local tempo followed through
//! changes, beat times by dynamic programming (Ellis 2007: onsets rewarded,
//! spacing other than the local period penalized), the beats' level
//! (kept, halved where eighths were tracked or doubled where half notes
//! were, by a learned score over the harmony's periodicity, how alternate
//! beats differ, what repeats halfway through the beat and the tempo:
//! [`bar_model::level`]), their place (moved
//! onto the points between them where they were tracked on the off-beats,
//! by a learned score over the bass and the onsets between and how
//! bar-like each grid is: [`bar_model::offbeat`]), and the bars (meter
//! and downbeats): where they start by a cue per beat (for a bar of four,
//! a kernel over the bar) and how many beats they hold by a score per
//! length, all learned ([`bar_model`]) over the harmonic change, the bass
//! and the onsets at the beats, the phase then followed through slips by
//! dynamic programming. The MIREX beat F-measure scores the result.

use super::bar_model;
use super::spectrum::{self, Features};

/// The tempo search range, BPM.
pub const BPM_RANGE: (f64, f64) = (60.0, 200.0);

/// A point of the tempo curve: the local tempo at a beat.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TempoPoint {
    /// The beat, s.
    pub t: f64,
    /// Beats per minute there (the median of the five spacings around it).
    pub bpm: f64,
}

impl Analysis {
    /// The slowest and the fastest local tempo along the song, BPM.
    pub fn tempo_range(&self) -> (f64, f64) {
        self.tempo
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p.bpm), hi.max(p.bpm))
            })
    }
}

/// What the analysis found: the beat map.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Analysis {
    /// The median tempo, beats per minute.
    pub bpm: f64,
    /// Beat times, s.
    pub beats: Vec<f64>,
    /// Bar starts, s (a subset of the beats).
    pub downbeats: Vec<f64>,
    /// Beats in a bar.
    pub meter: usize,
    /// The tempo along the song, one point per beat.
    pub tempo: Vec<TempoPoint>,
}

fn autocorrelation(env: &[f64], max_lag: usize) -> Vec<f64> {
    (0..=max_lag)
        .map(|lag| {
            if lag >= env.len() {
                return 0.0;
            }
            env[lag..].iter().zip(env).map(|(a, b)| a * b).sum::<f64>() / (env.len() - lag) as f64
        })
        .collect()
}

fn at(ac: &[f64], x: f64) -> f64 {
    let i = x.floor() as usize;
    if i + 1 >= ac.len() {
        return 0.0;
    }
    let f = x - i as f64;
    ac[i] * (1.0 - f) + ac[i + 1] * f
}

/// How much an onset envelope repeats at a lag and at its multiples: the
/// mean of its autocorrelation over every multiple of the lag within the
/// same span (4 times the longest beat), so that a lag and its double are
/// compared on equal terms.
struct Comb {
    ac: Vec<f64>,
    span: f64,
    /// The shortest and the longest lag a beat may have, frames
    /// ([`BPM_RANGE`]).
    lags: (usize, usize),
    rate: f64,
}

impl Comb {
    fn new(env: &[f64], rate: f64) -> Option<Self> {
        let lags = (
            (60.0 / BPM_RANGE.1 * rate).floor() as usize,
            (60.0 / BPM_RANGE.0 * rate).ceil() as usize,
        );
        if env.len() < lags.1 * 4 {
            return None;
        }
        // Onset peaks are a frame or two wide while a period is rarely a
        // whole number of frames: smooth (triangle, ±3 frames = ±15 ms) so
        // every beat pair counts at the nearest lags.
        let smooth: Vec<f64> = (0..env.len())
            .map(|i| {
                let (mut sum, mut w) = (0.0, 0.0);
                for d in -3i64..=3 {
                    let j = i as i64 + d;
                    if j >= 0 && (j as usize) < env.len() {
                        let k = 4.0 - d.abs() as f64;
                        sum += k * env[j as usize];
                        w += k;
                    }
                }
                sum / w
            })
            .collect();
        Some(Comb {
            ac: autocorrelation(&smooth, lags.1 * 4 + 2),
            span: (lags.1 * 4) as f64,
            lags,
            rate,
        })
    }

    /// The comb at `lag` (frames).
    fn at_lag(&self, lag: f64) -> f64 {
        let k = (self.span / lag).floor().max(1.0) as usize;
        (1..=k).map(|i| at(&self.ac, lag * i as f64)).sum::<f64>() / k as f64
    }

    /// The lag whose multiples the comb favours most, weighted by a broad
    /// prior (one octave standard deviation around 120 BPM), taken at the
    /// double tempo where that is nearly as strong, refined.
    fn period(&self) -> f64 {
        let prior = |lag: f64| {
            let bpm = 60.0 * self.rate / lag;
            (-0.5 * (bpm / 120.0).log2().powi(2)).exp()
        };
        // A fine grid: a period is rarely a whole number of frames, and a
        // multiple's drift would otherwise leave the comb behind.
        let best = (self.lags.0 * 4..=self.lags.1 * 4)
            .map(|l| l as f64 / 4.0)
            .max_by(|a, b| (self.at_lag(*a) * prior(*a)).total_cmp(&(self.at_lag(*b) * prior(*b))))
            .unwrap_or(self.lags.1 as f64);
        // The beat is the fastest strong level: when the double tempo's comb
        // is nearly as strong (its odd multiples, the off-beats, are as
        // strong as the beats), the prior's preference for a slower level
        // was a tie.
        let half = best / 2.0;
        let best = if half >= self.lags.0 as f64 && self.at_lag(half) >= 0.8 * self.at_lag(best) {
            half
        } else {
            best
        };
        self.refined(best)
    }

    /// The lag of the comb's highest value from `from` to `to` in steps of
    /// `step` frames (`lag` itself unless one is higher), and that value.
    fn peak_between(&self, lag: f64, range: (f64, f64), step: f64) -> (f64, f64) {
        peak_between(|x| self.at_lag(x), lag, range, step)
    }

    /// The comb's peak within ±0.25 frames of `lag`, without the prior.
    fn refined(&self, lag: f64) -> f64 {
        self.peak_between(lag, (lag - 0.25, lag + 0.25), 0.01).0
    }

    /// The comb's highest value within ±3 % of `lag`, and its lag.
    fn peak_near(&self, lag: f64) -> (f64, f64) {
        self.peak_between(lag, (0.97 * lag, 1.03 * lag), 0.05)
    }

    /// `period`, or two thirds of it where the comb there is nearly as
    /// strong ([`TRIPLE_TIE`]): the prior around 120 BPM can settle on a
    /// period of three halves of the beat (a salsa at 180 BPM heard at
    /// 120, its three-three-two accents repeating at the dotted quarter),
    /// where the beat itself repeats as strongly.
    fn with_faster_triple(&self, period: f64) -> f64 {
        let (lag, value) = self.peak_near(period * 2.0 / 3.0);
        if lag >= self.lags.0 as f64 && value >= TRIPLE_TIE * self.peak_near(period).1 {
            self.refined(lag)
        } else {
            period
        }
    }
}

/// The lag of `comb`'s highest value from `from` to `to` in steps of
/// `step` frames (`lag` itself unless one is higher), and that value: the
/// scan the global comb and the local one share.
fn peak_between(comb: impl Fn(f64) -> f64, lag: f64, (from, to): (f64, f64), step: f64) -> (f64, f64) {
    let mut best = (lag, comb(lag));
    let mut x = from;
    while x <= to {
        let v = comb(x);
        if v > best.1 {
            best = (x, v);
        }
        x += step;
    }
    best
}

/// How strong the comb at two thirds of the period must be, against the
/// period's, to take it. Chosen on the training songs: at 0.85, 17 of the
/// 27 tracked at three halves (or three quarters, or three times) of the
/// notated beat pass it, and none of the 585 tracked at a right level (at
/// 0.8, 18 and 3; at 0.9, 15 and none).
const TRIPLE_TIE: f64 = 0.85;

/// The beat period in envelope frames ([`Comb::period`]): the lag whose
/// multiples (1 to 4) the autocorrelation favours most, weighted by a
/// broad prior (one octave standard deviation around 120 BPM), refined to
/// a hundredth of a frame, and taken at two thirds where that is nearly as
/// strong ([`Comb::with_faster_triple`]).
pub fn beat_period(env: &[f64], rate: f64) -> Option<f64> {
    let comb = Comb::new(env, rate)?;
    Some(comb.with_faster_triple(comb.period()))
}

/// The local beat period in frames at every frame: the global `period`
/// followed through tempo changes. Every second, the lag within −22 % to
/// +28 % of the period whose multiples (1 to [`LOCAL_MULTIPLES`]) the
/// autocorrelation of the surrounding [`LOCAL_WINDOW_S`] favours most
/// (taken at two thirds where that is nearly as strong:
/// [`with_faster_local_triple`]); a median over five of those, held
/// between them.
fn local_periods(env: &[f64], rate: f64, period: f64) -> Vec<f64> {
    let n = env.len();
    let step = rate.round().max(1.0) as usize;
    let half = (LOCAL_WINDOW_S * rate / 2.0) as usize;
    let (lo, hi) = (period * 0.78, period * 1.28);
    let mut centres = Vec::new();
    let mut picks = Vec::new();
    let mut c = 0;
    while c < n {
        let (a, b) = (c.saturating_sub(half), (c + half).min(n));
        let w = &env[a..b];
        let max_lag = (hi * LOCAL_MULTIPLES as f64).ceil() as usize + 2;
        let pick = if w.len() > max_lag + step {
            let ac = autocorrelation(w, max_lag);
            let comb = |lag: f64| (1..=LOCAL_MULTIPLES).map(|i| at(&ac, lag * i as f64)).sum::<f64>();
            let best = peak_between(comb, period, (lo, hi), 0.25).0;
            with_faster_local_triple(best, lo, comb)
        } else {
            period
        };
        centres.push(c);
        picks.push(pick);
        c += step;
    }
    let smooth: Vec<f64> = (0..picks.len())
        .map(|i| {
            let mut v: Vec<f64> = picks[i.saturating_sub(2)..(i + 3).min(picks.len())].to_vec();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        })
        .collect();
    (0..n)
        .map(|k| smooth.get(k / step).copied().unwrap_or(period))
        .collect()
}

/// `pick`, or two thirds of it where that (±3 %) is still at least `lo`
/// and the local `comb` there (its peak within ±3 %) is nearly as strong
/// ([`LOCAL_TRIPLE_TIE`]). After a tempo jump of +20 %, one and a half of
/// the new beat lies inside the window around the global period (at
/// 1.25 of it) and a groove of eighths repeats there about as well as at
/// the beat: the local period settled on it, two thirds of the new
/// tempo. The check can act only where the pick is at least 1.21 times
/// the global period (a local tempo 17 % or more below the global one);
/// near the global period two thirds of the pick lies below the window
/// and nothing changes. A slowing of that size whose comb at two thirds
/// is nearly as strong would be read at 3/2 of its tempo.
fn with_faster_local_triple(pick: f64, lo: f64, comb: impl Fn(f64) -> f64) -> f64 {
    let faster = pick * 2.0 / 3.0;
    if faster * 0.97 < lo {
        return pick;
    }
    let (lag, value) = peak_between(&comb, faster, (faster * 0.97, faster * 1.03), 0.25);
    if value >= LOCAL_TRIPLE_TIE * comb(pick) {
        lag
    } else {
        pick
    }
}

/// How strong the local comb at two thirds of the pick must be, against
/// the pick's, to take it ([`with_faster_local_triple`]). Chosen on the
/// training songs between two values named before either was built: the
/// tempo right on 628 of 651 at 0.75, 625 at 0.85 (the global check's
/// [`TRIPLE_TIE`]), 624 without the check; only songs with a tempo jump
/// changed. docs/results.md, section i, the eighteenth round.
const LOCAL_TRIPLE_TIE: f64 = 0.75;

/// Seconds of music each local period is read from.
const LOCAL_WINDOW_S: f64 = 8.0;

/// How many multiples of a lag the local comb sums. With three, a groove
/// of eighths can repeat about as well at one and a half beats (its
/// multiples 1.5, 3 and 4.5 beats) as at the beat (1, 2 and 3): after a
/// jump to 119 BPM one song settled at 80, two thirds of the new tempo.
/// With four, the beat's comb reaches the bar of four beats and the slower
/// lag's six beats, and that song follows the jump. Chosen on the
/// training songs (scripts/beats/train_bars.py's, one machine's
/// rendering): the tempo right on 623 of 651 with four, 613 with three
/// (624 with five, 622 with six, tried after); docs/results.md, section i,
/// the sixteenth round.
const LOCAL_MULTIPLES: usize = 4;

/// How much [`track_beats`] charges a spacing other than the local period:
/// this times the squared log of their ratio, against an envelope of unit
/// RMS. At Ellis's 100 a gap 5 % short cost 0.26, less than the peaks of a
/// groove with a strong note on every sixteenth: a march at 139 BPM was
/// tracked with its beats sliding through the bar (F 0.41). Chosen on the
/// training songs (one machine's rendering; mean F, F ≥ 0.9, tempo right,
/// downbeats right): 0.877 / 526 / 628 / 516 at 100, 0.878 / 529 / 628 /
/// 519 at 200, 0.879 / 529 / 628 / 519 at 400, 0.876 / 524 / 622 / 515 at
/// 800. Tighter, the chain cannot follow rubato: at 1600 the tempo is
/// right on 82 of the 103 rubato songs (97 at 100 and at 400). Not kept
/// by heldout28's rule (which did not count the tempo); kept by
/// heldout29's: docs/results.md, section i, the twenty-first and
/// twenty-third rounds.
const BEAT_TIGHTNESS: f64 = 400.0;

/// Beat frames by dynamic programming over the envelope (Ellis 2007): each
/// frame's score is its onset plus the best predecessor's score less a
/// penalty for a spacing other than the local period there (none if no
/// chain is worth continuing).
fn track_beats(env: &[f64], periods: &[f64]) -> Vec<usize> {
    let n = env.len();
    let mut score = vec![f64::NEG_INFINITY; n];
    let mut back = vec![usize::MAX; n];
    for t in 0..n {
        let period = periods[t];
        let (lo, hi) = ((period * 0.5).round() as usize, (period * 2.0).round() as usize);
        let mut best = 0.0;
        let mut from = usize::MAX;
        for gap in lo.max(1)..=hi {
            let Some(p) = t.checked_sub(gap) else { break };
            if score[p] == f64::NEG_INFINITY {
                continue;
            }
            let penalty = BEAT_TIGHTNESS * (gap as f64 / period).ln().powi(2);
            let s = score[p] - penalty;
            if s > best {
                best = s;
                from = p;
            }
        }
        score[t] = env[t] + best.max(0.0);
        back[t] = if best > 0.0 { from } else { usize::MAX };
    }
    // End at the best score within the last period, then walk back.
    let last_period = periods.last().copied().unwrap_or(1.0);
    let tail = n.saturating_sub(last_period.ceil() as usize);
    let Some(mut t) = (tail..n).max_by(|a, b| score[*a].total_cmp(&score[*b])) else {
        return Vec::new();
    };
    let mut beats = vec![t];
    while back[t] != usize::MAX {
        t = back[t];
        beats.push(t);
    }
    beats.reverse();
    beats
}

/// The bar lengths the analysis chooses between, in tracked beats. (A bar
/// of 8, four beats whose eighths were tracked, was tried twice and
/// dropped: both times it halved the demo music; docs/results.md,
/// section i.)
pub const BAR_LENGTHS: [usize; 5] = [2, 3, 4, 5, 6];

/// What each tracked beat says of a bar starting on it, as z-scores over
/// the song: the harmonic change into it (chroma of the beat against the
/// beat before), its bass onset and its onset.
struct BeatCues {
    change: Vec<f64>,
    bass: Vec<f64>,
    onset: Vec<f64>,
    /// The chroma of each beat (summed over its frames).
    chroma: Vec<[f64; 12]>,
    /// log of the mean onset halfway between beats over the mean onset
    /// at them: high when the beat heard is half the played one.
    between: f64,
    /// The harmonic change over two beats ([`BeatCues::novelty`]).
    novelty2: Vec<f64>,
}

impl BeatCues {
    fn new(features: &Features, frames: &[usize]) -> Self {
        let n = frames.len();
        let segment = |i: usize| {
            let (a, b) = (frames[i], frames.get(i + 1).copied().unwrap_or(features.chroma.len()));
            let mut c = [0.0f64; 12];
            for f in &features.chroma[a.min(features.chroma.len())..b.min(features.chroma.len())] {
                for (x, v) in c.iter_mut().zip(f) {
                    *x += v;
                }
            }
            c
        };
        let chroma: Vec<[f64; 12]> = (0..n).map(segment).collect();
        let change: Vec<f64> = (0..n)
            .map(|i| {
                if i == 0 {
                    0.0
                } else {
                    1.0 - cosine(&chroma[i - 1], &chroma[i])
                }
            })
            .collect();
        let bass: Vec<f64> = frames.iter().map(|&k| peak(&features.low, k)).collect();
        let onset: Vec<f64> = frames.iter().map(|&k| peak(&features.onset, k)).collect();
        let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len().max(1) as f64;
        let mids: Vec<f64> = midpoints(frames)
            .into_iter()
            .map(|k| peak(&features.onset, k))
            .collect();
        let log_ratio = |a: f64, b: f64| if a > 0.0 && b > 0.0 { (a / b).ln() } else { 0.0 };
        let between = log_ratio(mean(&mids), mean(&onset));
        let mut cues = BeatCues {
            chroma,
            change: z_scores(&change),
            bass: z_scores(&bass),
            onset: z_scores(&onset),
            between,
            novelty2: Vec::new(),
        };
        cues.novelty2 = cues.novelty(2);
        cues
    }

    /// The harmonic change into each beat at the scale of `w` beats: the
    /// chroma of the `w` beats before it against that of the `w` from it,
    /// as z-scores (0 where either side is short).
    fn novelty(&self, w: usize) -> Vec<f64> {
        let n = self.chroma.len();
        let sum = |a: usize, b: usize| {
            let mut c = [0.0f64; 12];
            for f in &self.chroma[a..b] {
                for (x, v) in c.iter_mut().zip(f) {
                    *x += v;
                }
            }
            c
        };
        let raw: Vec<f64> = (0..n)
            .map(|i| {
                if i < w || i + w > n {
                    0.0
                } else {
                    1.0 - cosine(&sum(i - w, i), &sum(i, i + w))
                }
            })
            .collect();
        z_scores(&raw)
    }

    /// The three cues summed at each beat.
    fn strength(&self) -> Vec<f64> {
        (0..self.change.len())
            .map(|i| self.change[i] + self.bass[i] + self.onset[i])
            .collect()
    }

    /// How every other beat differs from the beats between, in size: in
    /// the harmonic change, the bass onset and the onset. The level reads
    /// it on the tracked beats and on the halved ones (a backbeat's
    /// eighths halved are its quarters, which still alternate, kick and
    /// snare; its quarters halved are its half notes).
    fn alternation_sizes(&self) -> [f64; 3] {
        [&self.change, &self.bass, &self.onset].map(|x| contrast(x, 2, 0).abs())
    }

    /// The cue the bar's phase is followed by.
    fn phase_cue(&self) -> Vec<f64> {
        let cue: Vec<f64> = (0..self.change.len())
            .map(|i| bar_model::phase_score(&self.phase_inputs(i)))
            .collect();
        z_scores(&cue)
    }

    /// The cue a bar of `length` beats is phased by: the bar kernel's
    /// at [`bar_model::KERNEL_LENGTH`], the per-beat `cue` at any other.
    fn cue_for<'a>(&self, length: usize, cue: &'a [f64]) -> std::borrow::Cow<'a, [f64]> {
        if length != bar_model::KERNEL_LENGTH {
            return cue.into();
        }
        z_scores(&self.kernel_cue()).into()
    }

    /// The bar kernel's score at each beat (how much it says that a bar
    /// of [`bar_model::KERNEL_LENGTH`] starts there).
    fn kernel_cue(&self) -> Vec<f64> {
        let inputs = self.kernel_inputs(bar_model::KERNEL_LENGTH);
        (0..inputs.len())
            .map(|i| {
                let mut window = [[0.0; bar_model::KERNEL_INPUTS]; bar_model::KERNEL_OFFSETS.len()];
                for (row, o) in window.iter_mut().zip(bar_model::KERNEL_OFFSETS) {
                    if let Some(x) = i.checked_add_signed(o).and_then(|j| inputs.get(j)) {
                        *row = *x;
                    }
                }
                bar_model::kernel_score(&window)
            })
            .collect()
    }

    /// How much these beats look like the beats of bars: the bar model's
    /// best length's score, and the bar kernel's mean at its best phase.
    fn bar_likeness(&self, beat_s: f64) -> (f64, f64) {
        let best_length = candidates(self, &self.phase_cue(), beat_s)
            .iter()
            .map(|c| bar_model::score(&c.features))
            .fold(f64::NEG_INFINITY, f64::max);
        let best_phase = phase_means(&self.kernel_cue(), bar_model::KERNEL_LENGTH)
            .into_iter()
            .fold(f64::NEG_INFINITY, f64::max);
        (best_length, best_phase)
    }

    /// What the bar kernel weighs at each beat (see
    /// [`bar_model::KERNEL_INPUT_NAMES`]) for a bar of `length`: the
    /// three cues, the harmonic change over two beats and over the bar.
    fn kernel_inputs(&self, length: usize) -> Vec<[f64; bar_model::KERNEL_INPUTS]> {
        let over_bar = self.novelty(length);
        (0..self.change.len())
            .map(|i| {
                [
                    self.change[i],
                    self.bass[i],
                    self.onset[i],
                    self.novelty2[i],
                    over_bar[i],
                ]
            })
            .collect()
    }

    /// What the phase cue weighs at beat `i` (see
    /// [`bar_model::PHASE_INPUT_NAMES`]): the three cues at the beat and
    /// at its two neighbours (a chord pushed ahead of the bar changes on
    /// the beat before it), and the harmonic change over two beats.
    fn phase_inputs(&self, i: usize) -> [f64; bar_model::PHASE_INPUTS] {
        let at = |x: &[f64], j: Option<usize>| j.and_then(|j| x.get(j)).copied().unwrap_or(0.0);
        let mut f = [0.0; bar_model::PHASE_INPUTS];
        for (k, j) in [i.checked_sub(1), Some(i), Some(i + 1)].into_iter().enumerate() {
            f[3 * k] = at(&self.change, j);
            f[3 * k + 1] = at(&self.bass, j);
            f[3 * k + 2] = at(&self.onset, j);
        }
        f[9] = at(&self.novelty2, Some(i));
        f
    }
}

/// The largest of `x` within two frames of frame `k` (an onset's peak
/// near a beat; 0 past the end).
fn peak(x: &[f64], k: usize) -> f64 {
    x[k.saturating_sub(2).min(x.len())..(k + 3).min(x.len())]
        .iter()
        .fold(0.0f64, |m, v| m.max(*v))
}

fn cosine(a: &[f64; 12], b: &[f64; 12]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    let na: f64 = a.iter().map(|x| x * x).sum::<f64>().sqrt();
    let nb: f64 = b.iter().map(|x| x * x).sum::<f64>().sqrt();
    if na > 0.0 && nb > 0.0 {
        dot / (na * nb)
    } else {
        1.0
    }
}

fn z_scores(x: &[f64]) -> Vec<f64> {
    let m = x.iter().sum::<f64>() / x.len().max(1) as f64;
    let sd = (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / x.len().max(1) as f64).sqrt();
    x.iter().map(|v| if sd > 0.0 { (v - m) / sd } else { 0.0 }).collect()
}

/// The mean of `x` at every `length`-th beat from `phase`, less its mean
/// at the other beats.
fn contrast(x: &[f64], length: usize, phase: usize) -> f64 {
    let (mut on, mut non, mut off, mut noff) = (0.0, 0usize, 0.0, 0usize);
    for (i, v) in x.iter().enumerate() {
        if i % length == phase {
            on += v;
            non += 1;
        } else {
            off += v;
            noff += 1;
        }
    }
    on / non.max(1) as f64 - off / noff.max(1) as f64
}

/// The share of whole bars (of `length` beats from `phase`) in which the
/// bar's first beat has the largest `x` of the bar.
fn leads(x: &[f64], length: usize, phase: usize) -> f64 {
    let bars: Vec<&[f64]> = x.get(phase..).unwrap_or(&[]).chunks_exact(length).collect();
    let led = bars.iter().filter(|b| b.iter().skip(1).all(|v| *v < b[0])).count();
    led as f64 / bars.len().max(1) as f64
}

/// How much alternate bars (of `length` beats from `phase`) differ in `x`:
/// the mean of `x` at every other bar's first beat less its mean at the
/// others' first beats, in size. A bar half the played one alternates a
/// strong start (the bar's) and a weak one (its middle).
fn alternation(x: &[f64], length: usize, phase: usize) -> f64 {
    let starts: Vec<f64> = x.iter().skip(phase).step_by(length.max(1)).copied().collect();
    let mean = |v: Vec<f64>| v.iter().sum::<f64>() / v.len().max(1) as f64;
    if starts.len() < 2 {
        return 0.0;
    }
    let even = mean(starts.iter().step_by(2).copied().collect());
    let odd = mean(starts.iter().skip(1).step_by(2).copied().collect());
    (even - odd).abs()
}

/// The lengths whose [`alternation`] is weighed: a bar of 2 that is one
/// of 4, a bar of 3 that is one of 6.
const HALVED_LENGTHS: [usize; 2] = [2, 3];

/// The mean of `x` over the beats of each phase of a bar of `length`
/// (0 for a phase with no beat).
fn phase_means(x: &[f64], length: usize) -> Vec<f64> {
    (0..length)
        .map(|p| {
            let v: Vec<f64> = x.iter().skip(p).step_by(length).copied().collect();
            v.iter().sum::<f64>() / v.len().max(1) as f64
        })
        .collect()
}

/// What [`bar_model::level`] weighs (see
/// [`bar_model::LEVEL_FEATURE_NAMES`]): the harmony's periodicity (for
/// each span of 2 to 8 beats, the harmonic change at that scale at its
/// best phase: chords held for four tracked beats at a bar of four
/// quarters, for eight at a bar of eighths), how the alternate beats
/// differ in each cue, tracked and `halved` (the cues of the halved
/// beats), how bar-like the beats are at each level
/// ([`level_likeness`]), how regularly the music repeats at half the
/// tracked beat (`under`: [`under_the_beat`]), and the tempo.
fn level_features(
    cues: &BeatCues,
    halved: &BeatCues,
    beat_s: f64,
    likeness: [(f64, f64); 3],
    under: [f64; 3],
) -> [f64; bar_model::LEVEL_FEATURES] {
    let mut f = [0.0; bar_model::LEVEL_FEATURES];
    for (k, w) in (LEVEL_SPANS.0..=LEVEL_SPANS.1).enumerate() {
        let novelty = cues.novelty(w);
        f[k] = phase_means(&novelty, w).into_iter().fold(f64::NEG_INFINITY, f64::max);
    }
    let spans = LEVEL_SPANS.1 - LEVEL_SPANS.0 + 1;
    let alternations = cues.alternation_sizes().into_iter().chain(halved.alternation_sizes());
    for (k, x) in alternations.enumerate() {
        f[spans + k] = x;
    }
    for (k, (length, phase)) in likeness.into_iter().enumerate() {
        f[spans + 6 + 2 * k] = length;
        f[spans + 7 + 2 * k] = phase;
    }
    f[spans + 12..spans + 15].copy_from_slice(&under);
    f[spans + 15] = (beat_s / 0.5).log2();
    f[spans + 16] = 1.0;
    f
}

/// How regularly the music repeats at half the tracked beat: the
/// autocorrelation ([`repeat_at`]) at half `period` (frames) of the bass
/// onset, the onset and the harmonic change frame by frame
/// ([`harmonic_change_frames`]). Under beats tracked at the notated level
/// the eighths sound; under tracked eighths the sixteenths seldom do;
/// under tracked half notes the quarters always do, and the chords move
/// on them.
fn under_the_beat(features: &Features, period: f64) -> [f64; 3] {
    let half_width = (UNDER_SMOOTH_S * features.rate / 2.0).round() as usize;
    let change = harmonic_change_frames(&features.chroma, half_width);
    [&features.low, &features.onset, &change].map(|x| repeat_at(x, period / 2.0))
}

/// The span, s, over which [`harmonic_change_frames`] averages the chroma
/// before comparing neighbouring frames.
const UNDER_SMOOTH_S: f64 = 0.1;

/// Each frame's harmonic change: one less the cosine between the chroma
/// averaged over the `half_width` frames either side of it and of the
/// frame before (0 at the first frame), each frame's chroma at unit length
/// first so that a loud attack counts as much as the chord it sounds.
fn harmonic_change_frames(chroma: &[[f64; 12]], half_width: usize) -> Vec<f64> {
    let n = chroma.len();
    let mut prefix = vec![[0.0f64; 12]; n + 1];
    for (i, c) in chroma.iter().enumerate() {
        let norm = c.iter().map(|v| v * v).sum::<f64>().sqrt();
        for j in 0..12 {
            prefix[i + 1][j] = prefix[i][j] + if norm > 0.0 { c[j] / norm } else { 0.0 };
        }
    }
    let smooth = |k: usize| {
        let (a, b) = (k.saturating_sub(half_width), (k + half_width + 1).min(n));
        std::array::from_fn::<f64, 12, _>(|j| prefix[b][j] - prefix[a][j])
    };
    (0..n)
        .map(|k| {
            if k == 0 {
                0.0
            } else {
                1.0 - cosine(&smooth(k - 1), &smooth(k))
            }
        })
        .collect()
}

/// The autocorrelation of `x` at `lag` frames (linear between whole lags),
/// its mean removed, over its value at lag 0: 1 for a signal that repeats
/// exactly at `lag`, 0 for one that does not repeat there (or is flat, or
/// too short).
fn repeat_at(x: &[f64], lag: f64) -> f64 {
    let n = x.len();
    // (A lag that is not a number is out of range too.)
    if !(0.0..n as f64 - 1.0).contains(&lag) {
        return 0.0;
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let centred: Vec<f64> = x.iter().map(|v| v - mean).collect();
    let ac = autocorrelation(&centred, lag.ceil() as usize + 1);
    if ac[0] <= 0.0 {
        return 0.0;
    }
    at(&ac, lag) / ac[0]
}

/// How bar-like the tracked beats are kept (their cues `cues`), halved
/// and doubled ([`BeatCues::bar_likeness`]: the bar model's best length's
/// score, the bar kernel's best phase), `beat_s` apart as tracked. Chords
/// change on the beats of a bar: where eighths were tracked, the halved
/// beats make the better bars; where half notes were, the doubled ones.
fn level_likeness(cues: &BeatCues, halved: &BeatCues, doubled: &BeatCues, beat_s: f64) -> [(f64, f64); 3] {
    [
        cues.bar_likeness(beat_s),
        halved.bar_likeness(2.0 * beat_s),
        doubled.bar_likeness(0.5 * beat_s),
    ]
}

/// The frames halfway between each two of `frames`.
fn midpoints(frames: &[usize]) -> Vec<usize> {
    frames.windows(2).map(|w| (w[0] + w[1]) / 2).collect()
}

/// What [`bar_model::offbeat`] weighs (see
/// [`bar_model::OFFBEAT_FEATURE_NAMES`]): how often the point halfway
/// after a beat has the stronger bass onset and the stronger onset, and
/// how much more bar-like the points halfway are than the beats, to the
/// bar model and to the bar kernel. A hi-hat or a bass between the kicks
/// can carry the tracker onto the off-beats; the chords and the bars stay
/// on the beats.
fn offbeat_features(features: &Features, frames: &[usize], beat_s: f64) -> [f64; bar_model::OFFBEAT_FEATURES] {
    let mids = midpoints(frames);
    let share = |x: &[f64]| {
        let after = mids
            .iter()
            .zip(frames)
            .filter(|(&m, &b)| peak(x, m) > peak(x, b))
            .count();
        after as f64 / mids.len().max(1) as f64
    };
    let (on_length, on_phase) = BeatCues::new(features, frames).bar_likeness(beat_s);
    let (off_length, off_phase) = BeatCues::new(features, &mids).bar_likeness(beat_s);
    [
        share(&features.low),
        share(&features.onset),
        off_length - on_length,
        off_phase - on_phase,
        1.0,
    ]
}

/// The spans of beats, first and last, whose harmonic change
/// [`level_features`] reads.
const LEVEL_SPANS: (usize, usize) = (2, 8);

// The spans, the three contrasts tracked and halved, the three levels'
// bar likeness (two each), the three repeats under the beat, the tempo and
// the bias are the level's features, in that order.
const _: () = assert!(LEVEL_SPANS.1 - LEVEL_SPANS.0 + 1 + 6 + 6 + 3 + 2 == bar_model::LEVEL_FEATURES);

/// The beat frames at `level`: every other one from the stronger phase
/// (by the three cues), every third from the phase of the strongest onsets,
/// or with a frame halfway between each two added.
fn at_level(cues: &BeatCues, frames: &[usize], level: bar_model::Level) -> Vec<usize> {
    match level {
        bar_model::Level::Keep => frames.to_vec(),
        bar_model::Level::Halve => frames
            .iter()
            .skip(best_contrast(&cues.strength(), 2).0)
            .step_by(2)
            .copied()
            .collect(),
        bar_model::Level::Third => frames
            .iter()
            .skip(best_contrast(&cues.onset, 3).0)
            .step_by(3)
            .copied()
            .collect(),
        bar_model::Level::Double => {
            let mut out = Vec::with_capacity(frames.len() * 2);
            for (&beat, mid) in frames.iter().zip(midpoints(frames)) {
                out.push(beat);
                out.push(mid);
            }
            out.extend(frames.last());
            out
        }
    }
}

/// The phase of a bar of `length` beats where `x`'s [`contrast`] is
/// largest (the first on a tie), and that contrast.
fn best_contrast(x: &[f64], length: usize) -> (usize, f64) {
    (0..length.max(1))
        .map(|phase| (phase, contrast(x, length.max(1), phase)))
        .fold((0, f64::NEG_INFINITY), |best, c| if c.1 > best.1 { c } else { best })
}

/// Whether the onsets at the beats of `cues` group in threes rather than
/// twos: the onset's contrast (z-scored) at its best phase of three
/// beats exceeds its contrast at its best phase of two by more than
/// [`THIRDS_MARGIN`] ([`best_contrast`]). A 12/8 ballad tracked on its
/// triplet eighths accents every third of them, where a halving's every
/// other one crosses the beat.
fn groups_in_threes(cues: &BeatCues) -> bool {
    best_contrast(&cues.onset, 3).1 - best_contrast(&cues.onset, 2).1 > THIRDS_MARGIN
}

/// How much more the onset must stand out every third beat than every
/// other for a halving to keep every third beat ([`groups_in_threes`]).
/// Looked at before it was built (the binary's cues at the tracked beats;
/// docs/results.md, section i, the twenty-eighth round): among the 178
/// songs of the training and the steered sets heldout25 to heldout31 that
/// the level halves and that are not tracked on triplets, the difference
/// is at most 0.31 (0.26 on the training songs); Ballad128 tracked on its
/// triplets, 1.21 to 1.40 on three sets.
const THIRDS_MARGIN: f64 = 0.5;

/// One bar length considered: its best phase (by the phase cue) and what
/// [`bar_model`] weighs (see [`bar_model::FEATURES`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BarCandidate {
    /// Tracked beats per bar, one of [`BAR_LENGTHS`].
    pub beats: usize,
    /// The beat (0-based) the first whole bar starts on, at that length.
    pub phase: usize,
    /// The features, in the order of [`bar_model::FEATURE_NAMES`].
    pub features: [f64; bar_model::FEATURES],
}

/// Every bar length of [`BAR_LENGTHS`], at its best phase by `cue` (the
/// per-beat phase cue of `cues`), with its features. (Read at the bar
/// kernel's phase for a bar of four, the features chose the length worse:
/// right on 0.832 of the training songs with styles left out, against
/// 0.868; so the kernel phases the bars only once the length is chosen,
/// in [`bars`].)
fn candidates(cues: &BeatCues, cue: &[f64], beat_s: f64) -> Vec<BarCandidate> {
    let novelty2 = &cues.novelty2;
    BAR_LENGTHS
        .iter()
        .map(|&length| {
            let means = phase_means(cue, length);
            let phase = (0..length).max_by(|a, b| means[*a].total_cmp(&means[*b])).unwrap_or(0);
            // For an even length, how far the beat half a bar on rises
            // towards the bar's start: a bar that is two bars.
            let half_share = if length % 2 == 0 {
                let half = (phase + length / 2) % length;
                let rest: Vec<f64> = (0..length)
                    .filter(|&q| q != phase && q != half)
                    .map(|q| means[q])
                    .collect();
                let base = if rest.is_empty() {
                    means.iter().sum::<f64>() / length as f64
                } else {
                    rest.iter().sum::<f64>() / rest.len() as f64
                };
                let top = means[phase] - base;
                if top > 1e-9 {
                    ((means[half] - base) / top).clamp(-1.0, 1.5)
                } else {
                    0.0
                }
            } else {
                0.0
            };
            let bar = (length as f64 * beat_s / 2.0).log2();
            let beat = (beat_s / 0.5).log2();
            let only = |l: usize, x: f64| if l == length { x } else { 0.0 };
            let mut f = vec![
                contrast(&cues.change, length, phase),
                contrast(&cues.bass, length, phase),
                contrast(&cues.onset, length, phase),
                half_share,
                bar,
                bar * bar,
            ];
            f.extend(BAR_LENGTHS.iter().map(|&l| only(l, 1.0)));
            f.push(only(2, beat));
            f.push(only(2, cues.between));
            f.push(leads(&cues.change, length, phase));
            f.push(leads(&cues.bass, length, phase));
            let novelty = cues.novelty((length / 2).max(1));
            f.push(contrast(&novelty, length, phase));
            f.push(
                (0..length)
                    .map(|ph| contrast(&novelty, length, ph))
                    .fold(f64::NEG_INFINITY, f64::max),
            );
            for halved in HALVED_LENGTHS {
                for x in [&cues.change, &cues.bass, &cues.onset, cue, novelty2] {
                    f.push(only(halved, alternation(x, length, phase)));
                }
            }
            debug_assert_eq!(
                f.len(),
                bar_model::FEATURES,
                "bar_model::FEATURE_NAMES and the features disagree"
            );
            let mut features = [0.0; bar_model::FEATURES];
            for (a, b) in features.iter_mut().zip(&f) {
                *a = *b;
            }
            BarCandidate {
                beats: length,
                phase,
                features,
            }
        })
        .collect()
}

/// The bar: its length in tracked beats, chosen among [`candidates`] by
/// [`bar_model`] (a linear score learned on generated
/// songs, scripts/beats/train_bars.py), and the beat each bar starts on,
/// followed by dynamic programming (a beat is the next beat of the bar,
/// or, at a price, it takes any place in the bar: a beat missed or added),
/// so that a slip costs a few bars, not the song.
fn bars(features: &Features, frames: &[usize], beat_s: f64) -> (usize, Vec<usize>) {
    let n = frames.len();
    if n < 8 {
        return (4, (0..n).step_by(4).collect());
    }
    let cues = BeatCues::new(features, frames);
    let cue = cues.phase_cue();
    let meter = candidates(&cues, &cue, beat_s)
        .iter()
        .max_by(|a, b| bar_model::score(&a.features).total_cmp(&bar_model::score(&b.features)))
        .map_or(4, |c| c.beats);
    (meter, follow_phase(&cues.cue_for(meter, &cue), meter))
}

/// The beats that start a bar of `meter` beats, by dynamic programming over
/// the cue: state = the beat's place in the bar.
fn follow_phase(cue: &[f64], meter: usize) -> Vec<usize> {
    let n = cue.len();
    if n == 0 {
        return Vec::new();
    }
    let slip = 4.0;
    let mut score = vec![vec![f64::NEG_INFINITY; meter]; n];
    let mut back = vec![vec![0usize; meter]; n];
    for (p, s) in score[0].iter_mut().enumerate() {
        *s = if p == 0 { cue[0] } else { 0.0 };
    }
    for i in 1..n {
        let (best_q, best) = (0..meter)
            .map(|q| (q, score[i - 1][q]))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, 0.0));
        for p in 0..meter {
            let q = (p + meter - 1) % meter;
            let (from, s) = if score[i - 1][q] >= best - slip {
                (q, score[i - 1][q])
            } else {
                (best_q, best - slip)
            };
            score[i][p] = s + if p == 0 { cue[i] } else { 0.0 };
            back[i][p] = from;
        }
    }
    let mut p = (0..meter)
        .max_by(|a, b| score[n - 1][*a].total_cmp(&score[n - 1][*b]))
        .unwrap_or(0);
    let mut places = vec![0usize; n];
    for i in (0..n).rev() {
        places[i] = p;
        p = back[i][p];
    }
    (0..n).filter(|&i| places[i] == 0).collect()
}

/// What the bar model weighs in a recording: its tracked beats and every
/// bar length considered (`chorus tempo --bar-features`, the training
/// data of scripts/beats/train_bars.py).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BarFeatures {
    /// The tracked beats, s.
    pub beats: Vec<f64>,
    /// One per [`BAR_LENGTHS`].
    pub candidates: Vec<BarCandidate>,
    /// What the phase cue weighs at each beat (see
    /// [`bar_model::PHASE_INPUT_NAMES`]).
    pub phase_inputs: Vec<[f64; bar_model::PHASE_INPUTS]>,
    /// What the bar kernel weighs at each beat, for a bar of
    /// [`bar_model::KERNEL_LENGTH`] (see [`bar_model::KERNEL_INPUT_NAMES`]).
    pub kernel_inputs: Vec<[f64; bar_model::KERNEL_INPUTS]>,
    /// The beats as tracked, before their level was chosen, s.
    pub found: Vec<f64>,
    /// What the level was chosen by (see
    /// [`bar_model::LEVEL_FEATURE_NAMES`]; none for too few beats).
    pub level_features: Option<[f64; bar_model::LEVEL_FEATURES]>,
    /// The level chosen: `leveled` are `found` kept, halved, doubled or
    /// every third of them.
    pub level: bar_model::Level,
    /// The beats at that level, s.
    pub leveled: Vec<f64>,
    /// What the move onto the off-beats was chosen by (see
    /// [`bar_model::OFFBEAT_FEATURE_NAMES`]; none for too few beats).
    pub offbeat_features: Option<[f64; bar_model::OFFBEAT_FEATURES]>,
    /// Whether `beats` are the points halfway between the `leveled` ones.
    pub moved: bool,
}

/// The tracked beats of a recording: beat frames, the features and the
/// envelope's frame rate.
struct Tracked {
    features: Features,
    /// The beat frames at the level chosen ([`Tracked::leveled`]), moved
    /// halfway on where they were tracked on the off-beats
    /// ([`Tracked::placed`]).
    frames: Vec<usize>,
    /// The frames the beat tracker found, before the level was chosen.
    found: Vec<usize>,
    /// What the level was chosen by, and the level.
    level: Option<([f64; bar_model::LEVEL_FEATURES], bar_model::Level)>,
    /// The frames at that level.
    leveled: Vec<usize>,
    /// What the move onto the off-beats was chosen by, and whether the
    /// beats were moved.
    offbeat: Option<([f64; bar_model::OFFBEAT_FEATURES], bool)>,
    period: f64,
}

fn track(samples: &[f32], sample_rate: u32) -> Option<Tracked> {
    let features = spectrum::features(samples, sample_rate);
    let env = &features.onset;
    let rate = features.rate;
    let period = beat_period(env, rate)?;
    let periods = local_periods(env, rate, period);
    let mut frames = track_beats(env, &periods);
    // Beats placed where nothing happens (a tempo-free intro, a fade): drop
    // those at either end whose onset is under a quarter of the median beat's.
    let mut values: Vec<f64> = frames.iter().map(|&k| peak(env, k)).collect();
    values.sort_by(|a, b| a.total_cmp(b));
    let median = values.get(values.len() / 2).copied().unwrap_or(0.0);
    while frames.first().is_some_and(|&k| peak(env, k) < 0.25 * median) {
        frames.remove(0);
    }
    while frames.last().is_some_and(|&k| peak(env, k) < 0.25 * median) {
        frames.pop();
    }
    // Silence, or one onset: no beat to keep.
    (frames.len() >= 2).then(|| {
        Tracked {
            features,
            found: frames.clone(),
            leveled: frames.clone(),
            frames,
            level: None,
            offbeat: None,
            period,
        }
        .leveled()
        .placed()
    })
}

/// Fewer tracked beats than this keep their level (too few to weigh).
const LEVEL_MIN_BEATS: usize = 8;

impl Tracked {
    /// The beats at the level [`bar_model::level`] chooses for them (a
    /// halving of beats whose onsets group in threes keeps every third:
    /// [`groups_in_threes`]).
    fn leveled(mut self) -> Self {
        if self.found.len() < LEVEL_MIN_BEATS {
            return self;
        }
        let cues = BeatCues::new(&self.features, &self.found);
        let [halved, doubled] = [bar_model::Level::Halve, bar_model::Level::Double]
            .map(|level| BeatCues::new(&self.features, &at_level(&cues, &self.found, level)));
        let beat_s = self.beat_s();
        let likeness = level_likeness(&cues, &halved, &doubled, beat_s);
        let under = under_the_beat(&self.features, beat_s * self.features.rate);
        let features = level_features(&cues, &halved, beat_s, likeness, under);
        let level = match bar_model::level(&features) {
            bar_model::Level::Halve if groups_in_threes(&cues) => bar_model::Level::Third,
            level => level,
        };
        self.frames = at_level(&cues, &self.found, level);
        self.leveled = self.frames.clone();
        self.level = Some((features, level));
        self
    }

    /// The beats moved onto the points halfway between them where
    /// [`bar_model::offbeat`] says they were tracked on the off-beats.
    fn placed(mut self) -> Self {
        if self.frames.len() < LEVEL_MIN_BEATS {
            return self;
        }
        let features = offbeat_features(&self.features, &self.frames, self.beat_s());
        let moved = bar_model::offbeat(&features);
        if moved {
            self.frames = midpoints(&self.frames);
        }
        self.offbeat = Some((features, moved));
        self
    }

    fn time(&self, k: usize) -> f64 {
        k as f64 / self.features.rate + self.features.offset_s - ONSET_LAG_S
    }

    fn beats(&self) -> Vec<f64> {
        self.frames.iter().map(|&k| self.time(k)).collect()
    }

    /// The median spacing of the beats, s.
    fn beat_s(&self) -> f64 {
        median_gap(&self.beats()).unwrap_or(self.period / self.features.rate)
    }
}

/// The median spacing of `beats`, s (`None` for fewer than two, or a
/// spacing that is not positive).
pub(crate) fn median_gap(beats: &[f64]) -> Option<f64> {
    let mut gaps: Vec<f64> = beats.windows(2).map(|w| w[1] - w[0]).collect();
    gaps.sort_by(f64::total_cmp);
    gaps.get(gaps.len() / 2).copied().filter(|g| *g > 0.0)
}

/// What the bar model weighs in a recording (see [`BarFeatures`]).
pub fn bar_features(samples: &[f32], sample_rate: u32) -> Option<BarFeatures> {
    let t = track(samples, sample_rate)?;
    let cues = BeatCues::new(&t.features, &t.frames);
    Some(BarFeatures {
        found: t.found.iter().map(|&k| t.time(k)).collect(),
        level_features: t.level.map(|(f, _)| f),
        level: t.level.map_or(bar_model::Level::Keep, |(_, l)| l),
        leveled: t.leveled.iter().map(|&k| t.time(k)).collect(),
        offbeat_features: t.offbeat.map(|(f, _)| f),
        moved: t.offbeat.is_some_and(|(_, m)| m),
        beats: t.beats(),
        candidates: candidates(&cues, &cues.phase_cue(), t.beat_s()),
        phase_inputs: (0..cues.change.len()).map(|i| cues.phase_inputs(i)).collect(),
        kernel_inputs: cues.kernel_inputs(bar_model::KERNEL_LENGTH),
    })
}

/// The beat map of a recording: beats, bars and the tempo along it.
pub fn analyze(samples: &[f32], sample_rate: u32) -> Option<Analysis> {
    let t = track(samples, sample_rate)?;
    let (meter, bar_starts) = bars(&t.features, &t.frames, t.beat_s());
    let beats = t.beats();
    let downbeats = bar_starts.iter().map(|&i| beats[i]).collect();
    let tempo = tempo_curve(&beats);
    let bpm = median_gap(&beats).map_or(60.0 * t.features.rate / t.period, |g| 60.0 / g);
    Some(Analysis {
        bpm,
        beats,
        downbeats,
        meter,
        tempo,
    })
}

/// One beat of the grid a choreographer reads: its bar (numbered from 1
/// at the first downbeat; 0 before it) and its count of eight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mark {
    /// The beat, s.
    pub t: f64,
    /// It starts a bar.
    pub downbeat: bool,
    /// The bar it lies in: 1 from the first downbeat on, 0 before it (a
    /// pick-up).
    pub bar: u32,
    /// Its count, 1 to 8, counted from the first downbeat (a pick-up
    /// counts back from 8).
    pub count: u8,
}

/// The grid of `beats` with its `downbeats` (a subset, as the analysis
/// gives them): each beat's bar and count of eight. A downbeat that is no
/// beat is left out.
pub fn marks(beats: &[f64], downbeats: &[f64]) -> Vec<Mark> {
    let is_down = |t: f64| downbeats.iter().any(|d| (d - t).abs() < 1e-9);
    let first = beats.iter().position(|&t| is_down(t));
    let mut bar = 0u32;
    beats
        .iter()
        .enumerate()
        .map(|(i, &t)| {
            let downbeat = is_down(t);
            if downbeat {
                bar += 1;
            }
            let since = match first {
                Some(f) => i as i64 - f as i64,
                None => i as i64,
            };
            Mark {
                t,
                downbeat,
                bar,
                count: (since.rem_euclid(8) + 1) as u8,
            }
        })
        .collect()
}

/// How late the flux's peak sits after a note starts, s: a frame's flux
/// compares it with the frame 20 ms before, and a note's energy reaches
/// the window's centre as the attack ends. Measured on the dev beat set
/// (scripts/beats, never on the held-out one): 9.2 ms median over 615
/// beats, 3.9–12.6 ms by song.
const ONSET_LAG_S: f64 = 0.009;

/// The local tempo at each beat: the median of the (up to) five spacings
/// around it.
fn tempo_curve(beats: &[f64]) -> Vec<TempoPoint> {
    let gaps: Vec<f64> = beats.windows(2).map(|w| w[1] - w[0]).collect();
    beats
        .iter()
        .enumerate()
        .filter_map(|(i, &t)| {
            let mut around: Vec<f64> = gaps[i.saturating_sub(2)..(i + 3).min(gaps.len())].to_vec();
            around.sort_by(f64::total_cmp);
            let g = *around.get(around.len() / 2)?;
            (g > 0.0).then(|| TempoPoint { t, bpm: 60.0 / g })
        })
        .collect()
}

/// The MIREX beat F-measure: an estimated beat within ± `window` s of a
/// reference beat (each matched once) is a hit; F = 2PR / (P + R).
pub fn f_measure(reference: &[f64], estimated: &[f64], window: f64) -> f64 {
    if reference.is_empty() || estimated.is_empty() {
        return 0.0;
    }
    let mut used = vec![false; estimated.len()];
    let mut hits = 0usize;
    for r in reference {
        let best = estimated
            .iter()
            .enumerate()
            .filter(|(i, e)| !used[*i] && (*e - r).abs() <= window)
            .min_by(|a, b| (a.1 - r).abs().total_cmp(&(b.1 - r).abs()))
            .map(|(i, _)| i);
        if let Some(i) = best {
            used[i] = true;
            hits += 1;
        }
    }
    let p = hits as f64 / estimated.len() as f64;
    let r = hits as f64 / reference.len() as f64;
    if p + r == 0.0 {
        0.0
    } else {
        2.0 * p * r / (p + r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn marks_number_the_bars_and_count_eights_from_the_first_downbeat() {
        let beats: Vec<f64> = (0..12).map(|k| f64::from(k) * 0.5).collect();
        // A pick-up of two beats, then bars of four.
        let downbeats = [1.0, 3.0, 5.0];
        let m = marks(&beats, &downbeats);
        let bars: Vec<u32> = m.iter().map(|m| m.bar).collect();
        let counts: Vec<u8> = m.iter().map(|m| m.count).collect();
        assert_eq!(bars, [0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3]);
        assert_eq!(counts, [7, 8, 1, 2, 3, 4, 5, 6, 7, 8, 1, 2]);
        assert_eq!(m.iter().filter(|m| m.downbeat).count(), 3);
    }

    /// The bar's phase is followed through a slip: bars of four from beat
    /// 1, then a beat missed after the fifth bar (the cue's peaks come one
    /// beat early from there), and the bars follow it within a bar.
    #[test]
    fn the_phase_follows_a_missed_beat() {
        let peaks: Vec<usize> = (0..5).map(|k| 1 + 4 * k).chain((0..6).map(|k| 20 + 4 * k)).collect();
        let cue: Vec<f64> = (0..44).map(|i| if peaks.contains(&i) { 2.0 } else { -0.5 }).collect();
        let starts = follow_phase(&cue, 4);
        assert_eq!(&starts[..5], &[1, 5, 9, 13, 17]);
        assert_eq!(&starts[starts.len() - 5..], &[24, 28, 32, 36, 40]);
        // The contrast of the peaks' own phase is the largest.
        let best = (0..4).max_by(|a, b| contrast(&cue[..20], 4, *a).total_cmp(&contrast(&cue[..20], 4, *b)));
        assert_eq!(best, Some(1));
        assert!((leads(&cue[..20], 4, 1) - 1.0).abs() < 1e-12);
        assert_eq!(leads(&cue[..20], 4, 2), 0.0);
    }

    #[test]
    fn alternate_bars_of_half_the_bar_differ() {
        // Strong on every fourth beat, medium two beats on, weak between:
        // bars of 2 alternate strong and medium starts, bars of 4 do not.
        let cue: Vec<f64> = (0..32).map(|i| [2.0, -1.0, 0.5, -1.0][i % 4]).collect();
        assert!((alternation(&cue, 2, 0) - 1.5).abs() < 1e-12);
        assert_eq!(alternation(&cue, 4, 0), 0.0);
        assert_eq!(alternation(&cue[..3], 4, 0), 0.0, "one bar: nothing to alternate");
    }

    /// Beats at 180 BPM, 60 frames a second (an onset every 20 frames),
    /// under louder accents every dotted quarter (every 30 frames, 120
    /// BPM), as a salsa's three-three-two accents make them. The prior
    /// around 120 BPM settles on the accents; two thirds of that, the beat,
    /// repeats nearly as strongly and is taken.
    #[test]
    fn a_period_of_three_halves_of_the_beat_is_taken_at_the_beat() {
        let rate = 60.0;
        let env: Vec<f64> = (0..2000)
            .map(|k| match k {
                k if k % 30 == 0 => 1.0,
                k if k % 20 == 0 => 0.75,
                _ => 0.0,
            })
            .collect();
        let comb = Comb::new(&env, rate).expect("long enough");
        let prior_pick = comb.period();
        let period = comb.with_faster_triple(prior_pick);
        println!("prior's pick {prior_pick:.2} frames, checked {period:.2}");
        assert!((prior_pick - 30.0).abs() < 0.3, "the prior's pick: {prior_pick:.2}");
        assert!((period - 20.0).abs() < 0.3, "the beat: {period:.2}");
        // A plain beat at 120 BPM (every 30 frames) with a louder one every
        // 60: two thirds of it (180 BPM) is in range but repeats weakly,
        // so the period stays.
        let duple: Vec<f64> = (0..2000)
            .map(|k| match k % 60 {
                0 => 1.0,
                30 => 0.6,
                _ => 0.0,
            })
            .collect();
        let comb = Comb::new(&duple, rate).expect("long enough");
        let period = comb.period();
        assert!((period - 30.0).abs() < 0.3, "the duple beat: {period:.2}");
        assert_eq!(comb.with_faster_triple(period), period);
    }

    /// After a jump the local pick may sit at one and a half of the new
    /// beat: two thirds of it is taken where the comb there is nearly as
    /// strong, not where it is weak, and never below the window.
    #[test]
    fn a_local_pick_at_three_halves_of_the_beat_is_taken_at_two_thirds() {
        // A comb peaked at lags 40 (the beat) and 60 (one and a half).
        let comb = |strength_at_beat: f64| {
            move |lag: f64| {
                let bump = |c: f64| (1.0 - ((lag - c) / 1.5).powi(2)).max(0.0);
                strength_at_beat * bump(40.0) + bump(60.0)
            }
        };
        let taken = with_faster_local_triple(60.0, 37.0, comb(0.8));
        assert!((taken - 40.0).abs() < 0.3, "nearly as strong: {taken}");
        assert_eq!(
            with_faster_local_triple(60.0, 37.0, comb(0.5)),
            60.0,
            "weak at the beat"
        );
        assert_eq!(
            with_faster_local_triple(60.0, 41.0, comb(0.8)),
            60.0,
            "below the window"
        );
    }

    /// Halving keeps every other beat from the phase whose cues are
    /// stronger, or every third from the phase of the strongest onsets
    /// where the onsets group in threes; doubling adds a beat halfway
    /// between each two; the level's features read how the alternate
    /// beats differ.
    #[test]
    fn a_change_of_level_keeps_the_stronger_beats_or_adds_the_middles() {
        let n = 12;
        // The odd beats carry the bass and the chord changes.
        let odd = |i: usize| if i % 2 == 1 { 1.0 } else { -1.0 };
        let cues = BeatCues {
            change: (0..n).map(|i| 0.5 * odd(i)).collect(),
            bass: (0..n).map(odd).collect(),
            onset: vec![0.0; n],
            chroma: vec![[0.0; 12]; n],
            between: -2.0,
            novelty2: vec![0.0; n],
        };
        let frames: Vec<usize> = (0..n).map(|i| 10 + 20 * i).collect();
        assert_eq!(
            at_level(&cues, &frames, bar_model::Level::Halve),
            [30, 70, 110, 150, 190, 230]
        );
        assert_eq!(
            at_level(&cues, &frames[..3], bar_model::Level::Double),
            [10, 20, 30, 40, 50]
        );
        assert_eq!(at_level(&cues, &frames, bar_model::Level::Keep), frames);
        // Every third beat from the phase of the strongest onsets.
        let accents = |length: usize, on: usize| BeatCues {
            change: vec![0.0; n],
            bass: vec![0.0; n],
            onset: (0..n).map(|i| if i % length == on { 2.0 } else { -1.0 }).collect(),
            chroma: vec![[0.0; 12]; n],
            between: 0.0,
            novelty2: vec![0.0; n],
        };
        assert_eq!(
            at_level(&accents(3, 2), &frames, bar_model::Level::Third),
            [50, 110, 170, 230]
        );
        // Onsets accented every third beat group in threes; every other
        // beat, or every fourth (which a bar of two also reads), in twos.
        assert!(groups_in_threes(&accents(3, 2)));
        assert!(!groups_in_threes(&accents(2, 1)));
        assert!(!groups_in_threes(&accents(4, 0)));
        // Halved, the kept beats alternate in the bass and not in the
        // harmonic change.
        let halved = BeatCues {
            change: vec![1.0; 6],
            bass: (0..6).map(odd).collect(),
            onset: vec![0.0; 6],
            chroma: vec![[0.0; 12]; 6],
            between: 0.0,
            novelty2: vec![0.0; 6],
        };
        let f = level_features(
            &cues,
            &halved,
            0.25,
            [(1.0, 2.0), (3.0, 4.0), (5.0, 6.0)],
            [0.1, 0.2, 0.3],
        );
        assert_eq!(
            (f[7], f[8], f[9]),
            (1.0, 2.0, 0.0),
            "the alternate beats' contrasts, in size"
        );
        assert_eq!(
            (f[10], f[11], f[12]),
            (0.0, 2.0, 0.0),
            "the halved beats' alternate contrasts, in size"
        );
        assert_eq!(f[13..19], [1.0, 2.0, 3.0, 4.0, 5.0, 6.0], "the levels' bar likeness");
        assert_eq!(f[19..22], [0.1, 0.2, 0.3], "the repeats under the beat");
        assert_eq!((f[22], f[23]), (-1.0, 1.0), "tempo, bias");
    }

    /// A click every 20 frames repeats at 20 and not at 10: beats tracked
    /// at 20 have nothing halfway; a click every 10 repeats at both.
    #[test]
    fn repeats_are_read_at_a_lag_and_not_between() {
        let clicks = |every: usize| -> Vec<f64> { (0..2000).map(|k| f64::from(u8::from(k % every == 0))).collect() };
        let (beats, eighths) = (clicks(20), clicks(10));
        assert!(repeat_at(&beats, 20.0) > 0.95, "{}", repeat_at(&beats, 20.0));
        assert!(repeat_at(&beats, 10.0) < 0.0, "{}", repeat_at(&beats, 10.0));
        assert!(repeat_at(&eighths, 10.0) > 0.95);
        // Between whole lags: linear, so halfway to a peak is about half of it.
        assert!((repeat_at(&beats, 19.5) - 0.5 * (repeat_at(&beats, 19.0) + repeat_at(&beats, 20.0))).abs() < 1e-12);
        assert_eq!(repeat_at(&[1.0; 100], 10.0), 0.0, "a flat signal does not repeat");
        assert_eq!(repeat_at(&beats[..15], 20.0), 0.0, "too short for the lag");
        assert_eq!(repeat_at(&beats, f64::NAN), 0.0, "no lag");
    }

    /// The harmonic change frame by frame: none while a chord holds (at any
    /// loudness), a bump where it changes, widest where the smoothing
    /// windows straddle the change.
    #[test]
    fn harmonic_change_frames_peak_at_the_chord_change() {
        let mut c_major = [0.0; 12];
        let mut f_major = [0.0; 12];
        for p in [0, 4, 7] {
            c_major[p] = 1.0;
        }
        for p in [5, 9, 0] {
            f_major[p] = 1.0;
        }
        let loud_c = c_major.map(|v| 10.0 * v);
        let chroma: Vec<[f64; 12]> = (0..200)
            .map(|k| match k {
                0..=49 => c_major,
                50..=99 => loud_c,
                _ => f_major,
            })
            .collect();
        let change = harmonic_change_frames(&chroma, 5);
        assert!(
            change[..95].iter().all(|v| v.abs() < 1e-12),
            "the chord held, louder: no change"
        );
        let top = (0..200).max_by(|&a, &b| change[a].total_cmp(&change[b])).unwrap_or(0);
        assert!((95..=105).contains(&top), "the change peaks at frame {top}");
        assert!(
            change[110..].iter().all(|v| v.abs() < 1e-12),
            "no change once both windows hold F"
        );
    }

    /// Silence has no beat map (it used to give one beat at 120 BPM).
    #[test]
    fn silence_has_no_beats() {
        assert!(analyze(&vec![0.0; 22_050 * 6], 22_050).is_none());
    }

    #[test]
    fn f_measure_counts_each_match_once() {
        let r = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(f_measure(&r, &r, 0.07), 1.0);
        assert_eq!(
            f_measure(&r, &[1.05, 2.1, 3.0], 0.07),
            2.0 * (2.0 / 3.0) * 0.5 / (2.0 / 3.0 + 0.5)
        );
        // Two estimates near one reference: one hit.
        assert!((f_measure(&[1.0], &[0.99, 1.01], 0.07) - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(f_measure(&r, &[], 0.07), 0.0);
    }
}
