//! What the beat tracker hears: short-time spectra of a recording, reduced
//! to an onset envelope (spectral flux over log-spaced bands), the same
//! below 200 Hz (the kick and the bass), and a chroma vector (energy per
//! pitch class) per frame.

use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

/// Frames per second, nominally (the hop is a whole number of samples: see
/// [`hop`]).
pub const FRAME_RATE: f64 = 200.0;

/// The hop in samples, and the exact frame rate it gives.
pub fn hop(sample_rate: u32) -> (usize, f64) {
    let hop = (f64::from(sample_rate) / FRAME_RATE).round().max(1.0) as usize;
    (hop, f64::from(sample_rate) / hop as f64)
}

/// Bands of the onset envelope: log-spaced from [`LOWEST_HZ`] to
/// [`HIGHEST_HZ`] (or the Nyquist frequency).
pub const BANDS: usize = 36;
const LOWEST_HZ: f64 = 40.0;
const HIGHEST_HZ: f64 = 8000.0;
/// The kick and the bass: bands below this.
const LOW_HZ: f64 = 200.0;
/// Chroma from these frequencies (C2 to C7).
const CHROMA_HZ: (f64, f64) = (65.0, 2100.0);
/// The analysis window, s: 1 024 samples at 22.05 kHz, 2 048 at 44.1 kHz.
const WINDOW_S: f64 = 1024.0 / 22_050.0;
/// Each frame's flux compares it with the frame this long before (the
/// window overlaps its neighbours by far more than a hop).
const FLUX_LAG_S: f64 = 0.02;

/// The features of a recording, one value per frame.
#[derive(Debug, Clone)]
pub struct Features {
    /// Frames per second.
    pub rate: f64,
    /// The time of frame 0's centre, s (frame k is at `k / rate + offset_s`).
    pub offset_s: f64,
    /// Spectral flux over every band: how much new energy starts.
    pub onset: Vec<f64>,
    /// The same below 200 Hz.
    pub low: Vec<f64>,
    /// Energy per pitch class (C, C♯, …, B).
    pub chroma: Vec<[f64; 12]>,
}

/// One frame's analysis, shared by the whole-file features and the live
/// tracker: a Hann-windowed FFT of [`WINDOW_S`] of audio, reduced to band
/// powers (log-spaced) and pitch-class powers.
pub struct Analyzer {
    /// The window's length, samples.
    pub n: usize,
    /// The hop, samples.
    pub hop: usize,
    /// Frames per second (exact).
    pub rate: f64,
    window: Vec<f64>,
    band_of: Vec<Option<usize>>,
    class_of: Vec<Option<usize>>,
    low_bands: usize,
    lag: usize,
    fft: std::sync::Arc<dyn rustfft::Fft<f64>>,
    buf: Vec<Complex<f64>>,
}

/// A frame's band powers (before compression).
pub type Bands = [f64; BANDS];

impl Analyzer {
    /// The analysis at `sample_rate`.
    pub fn new(sample_rate: u32) -> Self {
        let (hop, rate) = hop(sample_rate);
        let sr = f64::from(sample_rate);
        // The same window in time at every rate (rustfft takes any length).
        let n = (sr * WINDOW_S).round().max(64.0) as usize;
        let window: Vec<f64> = (0..n)
            .map(|i| 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / n as f64).cos())
            .collect();
        let bin_hz = sr / n as f64;
        let nyquist_bin = n / 2;
        // Each bin's band (None: outside every band) and pitch class.
        let top = HIGHEST_HZ.min(sr / 2.0 * 0.95);
        let band_of: Vec<Option<usize>> = (0..=nyquist_bin)
            .map(|b| {
                let f = b as f64 * bin_hz;
                (f >= LOWEST_HZ && f < top).then(|| {
                    let x = (f / LOWEST_HZ).ln() / (top / LOWEST_HZ).ln();
                    ((x * BANDS as f64) as usize).min(BANDS - 1)
                })
            })
            .collect();
        let low_bands = band_of
            .iter()
            .enumerate()
            .filter(|(b, band)| band.is_some() && (*b as f64) * bin_hz < LOW_HZ)
            .filter_map(|(_, band)| *band)
            .max()
            .map_or(0, |b| b + 1);
        let class_of: Vec<Option<usize>> = (0..=nyquist_bin)
            .map(|b| {
                let f = b as f64 * bin_hz;
                (f >= CHROMA_HZ.0 && f <= CHROMA_HZ.1).then(|| {
                    let midi = 69.0 + 12.0 * (f / 440.0).log2();
                    (midi.round() as i64).rem_euclid(12) as usize
                })
            })
            .collect();
        Self {
            n,
            hop,
            rate,
            window,
            band_of,
            class_of,
            low_bands,
            lag: (FLUX_LAG_S * rate).round().max(1.0) as usize,
            fft: FftPlanner::<f64>::new().plan_fft_forward(n),
            buf: vec![Complex::new(0.0, 0.0); n],
        }
    }

    /// The time of a frame's centre after its first sample, s.
    pub fn centre_s(&self) -> f64 {
        self.n as f64 / 2.0 / (self.hop as f64 * self.rate)
    }

    /// Frames between the two a frame's flux compares.
    pub fn lag(&self) -> usize {
        self.lag
    }

    /// The band and pitch-class powers of the `n` samples of `input`.
    pub fn frame(&mut self, input: &[f32]) -> (Bands, [f64; 12]) {
        for (i, c) in self.buf.iter_mut().enumerate() {
            let x = input.get(i).copied().unwrap_or(0.0);
            *c = Complex::new(f64::from(x) * self.window[i], 0.0);
        }
        self.fft.process(&mut self.buf);
        let mut bands = [0.0f64; BANDS];
        let mut chroma = [0.0f64; 12];
        for (b, v) in self.buf.iter().take(self.n / 2 + 1).enumerate() {
            let p = v.norm_sqr();
            if let Some(band) = self.band_of[b] {
                bands[band] += p;
            }
            if let Some(class) = self.class_of[b] {
                chroma[class] += p;
            }
        }
        (bands, chroma)
    }

    /// The flux from `before` to `now` (log-compressed band powers): the
    /// new energy over every band, and below 200 Hz. Against the loudest
    /// neighbouring band a moment before: a vibrato or a glide is not a
    /// new note.
    pub fn flux(&self, now: &Bands, before: &Bands) -> (f64, f64) {
        let (mut all, mut low) = (0.0, 0.0);
        for b in 0..BANDS {
            let prev = before[b.saturating_sub(1)..(b + 2).min(BANDS)]
                .iter()
                .fold(f64::NEG_INFINITY, |m, v| m.max(*v));
            let rise = (now[b] - prev).max(0.0);
            all += rise;
            if b < self.low_bands {
                low += rise;
            }
        }
        (all, low)
    }
}

/// Log compression of band powers against a `reference` level.
pub fn compress(bands: &mut Bands, reference: f64) {
    for v in bands.iter_mut() {
        *v = (1.0 + *v / reference).ln();
    }
}

/// The features of `samples` (mono) at `sample_rate`.
pub fn features(samples: &[f32], sample_rate: u32) -> Features {
    let mut a = Analyzer::new(sample_rate);
    let (n, hop, rate) = (a.n, a.hop, a.rate);
    let frames = if samples.len() >= n {
        (samples.len() - n) / hop + 1
    } else {
        0
    };
    let mut bands = Vec::with_capacity(frames);
    let mut chroma = Vec::with_capacity(frames);
    for k in 0..frames {
        let (b, c) = a.frame(&samples[k * hop..k * hop + n]);
        bands.push(b);
        chroma.push(c);
    }
    // Log compression against the recording's own level, so that the
    // envelope does not depend on the gain.
    let mean: f64 = bands.iter().flat_map(|b| b.iter()).sum::<f64>() / (frames * BANDS).max(1) as f64;
    let reference = (mean * 1e-3).max(1e-20);
    for b in bands.iter_mut() {
        compress(b, reference);
    }
    let lag = a.lag();
    let mut onset = vec![0.0; frames];
    let mut low = vec![0.0; frames];
    for k in lag..frames {
        (onset[k], low[k]) = a.flux(&bands[k], &bands[k - lag]);
    }
    Features {
        rate,
        offset_s: n as f64 / 2.0 / f64::from(sample_rate),
        onset: normalized(&onset, rate),
        low: normalized(&low, rate),
        chroma,
    }
}

/// The local mean (half a second) removed, negative parts dropped, scaled
/// to unit RMS.
fn normalized(x: &[f64], rate: f64) -> Vec<f64> {
    let n = x.len();
    let half = (rate * 0.25) as usize;
    let mut prefix = vec![0.0; n + 1];
    for k in 0..n {
        prefix[k + 1] = prefix[k] + x[k];
    }
    let mut out: Vec<f64> = (0..n)
        .map(|k| {
            let (a, b) = (k.saturating_sub(half), (k + half + 1).min(n));
            (x[k] - (prefix[b] - prefix[a]) / (b - a) as f64).max(0.0)
        })
        .collect();
    let rms = (out.iter().map(|v| v * v).sum::<f64>() / n.max(1) as f64).sqrt();
    if rms > 0.0 {
        for v in out.iter_mut() {
            *v /= rms;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Clicks every half second: the onset peaks sit on them, at the
    /// frame whose centre is the click, and a 440 Hz tone is pitch class A.
    #[test]
    fn onsets_land_on_clicks_and_a_is_a() {
        let sr = 22_050u32;
        let mut s = vec![0.0f32; sr as usize * 4];
        for c in 1..8 {
            let at = c * sr as usize / 2;
            for i in 0..200 {
                s[at + i] += (0.8 * (-(i as f64) / 40.0).exp() * (i as f64 * 0.9).sin()) as f32;
            }
        }
        for (i, v) in s.iter_mut().enumerate() {
            *v += (0.1 * (std::f64::consts::TAU * 440.0 * i as f64 / f64::from(sr)).sin()) as f32;
        }
        let f = features(&s, sr);
        for c in 1..8 {
            let t = c as f64 * 0.5;
            let k = ((t - f.offset_s) * f.rate).round() as usize;
            let peak = (k.saturating_sub(10)..k + 10)
                .max_by(|a, b| f.onset[*a].total_cmp(&f.onset[*b]))
                .expect("frames");
            let at = peak as f64 / f.rate + f.offset_s;
            assert!((at - t).abs() < 0.03, "click at {t} s, onset peak at {at} s");
        }
        let total: [f64; 12] = f.chroma.iter().fold([0.0; 12], |mut acc, c| {
            for (a, v) in acc.iter_mut().zip(c) {
                *a += v;
            }
            acc
        });
        let loudest = (0..12).max_by(|a, b| total[*a].total_cmp(&total[*b])).expect("classes");
        assert_eq!(loudest, 9, "A is pitch class 9: {total:?}");
    }
}
