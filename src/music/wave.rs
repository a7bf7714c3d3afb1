//! A recording's outline for drawing under a time line: the peak level of
//! every 5 ms, with coarser levels (each the maximum of two below) so that
//! the peak over any span is read from two or three numbers, however far
//! the view is zoomed out. Pure.

/// The finest bin, s (to the nearest whole frame at the recording's rate).
pub const BIN_S: f64 = 0.005;

/// The peak |sample| of every [`BIN_S`] of a recording, and its mipmap.
#[derive(Debug, Clone, PartialEq)]
pub struct Outline {
    /// `levels[0]`: one peak per bin; `levels[l]`: per 2^l bins.
    levels: Vec<Vec<f32>>,
    /// One finest bin, s: whole frames, so exactly what the bins hold.
    bin_s: f64,
    duration_s: f64,
}

impl Outline {
    /// The outline of `samples` at `rate` frames a second, `channels`
    /// interleaved (the peak over all of them).
    pub fn new(samples: &[f32], rate: u32, channels: u16) -> Self {
        let rate = rate.max(1);
        let channels = usize::from(channels.max(1));
        let frames_per_bin = ((f64::from(rate) * BIN_S).round() as usize).max(1);
        let per_bin = frames_per_bin * channels;
        let finest: Vec<f32> = samples
            .chunks(per_bin)
            .map(|c| {
                c.iter()
                    .fold(0.0_f32, |m, s| if s.is_finite() { m.max(s.abs()) } else { m })
            })
            .collect();
        let mut levels = vec![finest];
        while levels.last().is_some_and(|l| l.len() > 1) {
            let next: Vec<f32> = levels
                .last()
                .map(|l| l.chunks(2).map(|p| p.iter().fold(0.0_f32, |m, v| m.max(*v))).collect())
                .unwrap_or_default();
            levels.push(next);
        }
        Self {
            levels,
            bin_s: frames_per_bin as f64 / f64::from(rate),
            duration_s: (samples.len() / channels) as f64 / f64::from(rate),
        }
    }

    /// The recording's length, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// The peak over `[t0, t1)` (s in the recording), 0 outside it: exact
    /// to a bin at the edges, read from the coarse levels in between (at
    /// most two numbers a level).
    pub fn peak(&self, t0: f64, t1: f64) -> f32 {
        let (t0, t1) = (t0.max(0.0), t1.min(self.duration_s));
        if !(t1 > t0) {
            return 0.0;
        }
        let n = self.levels[0].len();
        let mut a = ((t0 / self.bin_s).floor() as usize).min(n);
        let mut b = ((t1 / self.bin_s).ceil() as usize).min(n);
        let mut peak = 0.0_f32;
        for level in &self.levels {
            if a >= b {
                break;
            }
            if a % 2 == 1 {
                peak = peak.max(level.get(a).copied().unwrap_or(0.0));
                a += 1;
            }
            if b % 2 == 1 && a < b {
                b -= 1;
                peak = peak.max(level.get(b).copied().unwrap_or(0.0));
            }
            a /= 2;
            b /= 2;
        }
        peak
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A click at 1.0 s in silence shows in every span that holds it, at
    /// every zoom, and in none that does not.
    #[test]
    fn a_click_shows_where_it_is_at_every_scale() {
        let rate = 8_000;
        let mut s = vec![0.0_f32; rate as usize * 4];
        s[rate as usize] = -0.8;
        let o = Outline::new(&s, rate, 1);
        assert!((o.duration_s() - 4.0).abs() < 1e-9);
        for span in [0.01, 0.1, 0.5, 2.0] {
            assert_eq!(o.peak(1.0 - span / 2.0, 1.0 + span / 2.0), 0.8, "span {span}");
        }
        assert_eq!(o.peak(1.2, 3.9), 0.0);
        assert_eq!(o.peak(0.0, 0.9), 0.0);
        assert_eq!(o.peak(0.0, 4.0), 0.8);
        assert_eq!(o.peak(5.0, 6.0), 0.0, "past the end");
        assert_eq!(o.peak(2.0, 1.0), 0.0, "an empty span");
    }

    /// At 44.1 kHz a bin is 221 frames (5.011 ms), not 5 ms: a click
    /// 100 s in is read at 100 s, not a third of a second off.
    #[test]
    fn a_click_late_in_a_song_stays_on_its_time() {
        let rate = 44_100;
        let mut s = vec![0.0_f32; rate as usize * 120];
        s[rate as usize * 100] = 0.9;
        let o = Outline::new(&s, rate, 1);
        assert_eq!(o.peak(99.99, 100.01), 0.9);
        assert_eq!(o.peak(99.7, 99.98), 0.0);
        assert_eq!(o.peak(100.02, 100.4), 0.0);
        assert_eq!(o.peak(119.0, 120.0), 0.0, "the end is there");
    }

    /// A sine's peak is its amplitude, read from any span of a few periods.
    #[test]
    fn a_sine_reads_its_amplitude() {
        let rate = 22_050;
        let s: Vec<f32> = (0..rate * 3)
            .map(|i| 0.5 * (std::f32::consts::TAU * 220.0 * i as f32 / rate as f32).sin())
            .collect();
        let o = Outline::new(&s, rate as u32, 1);
        for (a, b) in [(0.1, 0.12), (0.5, 1.7), (0.0, 3.0)] {
            let p = o.peak(a, b);
            assert!((p - 0.5).abs() < 0.01, "{a}..{b}: {p}");
        }
    }

    /// Stereo: the peak of either channel, over the frames' time.
    #[test]
    fn stereo_takes_the_louder_channel() {
        let mut s = vec![0.0_f32; 2 * 1_000];
        s[2 * 500 + 1] = 0.6;
        let o = Outline::new(&s, 1_000, 2);
        assert!((o.duration_s() - 1.0).abs() < 1e-9);
        assert_eq!(o.peak(0.49, 0.51), 0.6);
        assert_eq!(o.peak(0.0, 0.45), 0.0);
    }

    /// NaN samples (a broken decoder) never poison the outline.
    #[test]
    fn not_a_number_reads_as_silence() {
        let o = Outline::new(&[f32::NAN, 0.25, f32::NAN], 100, 1);
        assert_eq!(o.peak(0.0, 1.0), 0.25);
    }
}
