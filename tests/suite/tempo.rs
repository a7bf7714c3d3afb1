//! Tempo and beat detection against tracks of known tempo (the synthesizer
//! knows where every beat is): BPM within 1 %, MIREX F-measure (±70 ms) of
//! 0.9 or more, over 70–180 BPM, with swing, noise and tempo-free intros.

use chorus::music::synth::{self, Track};
use chorus::music::tempo::{analyze, f_measure};

const SR: u32 = 22_050;

fn check(track: &Track) -> (f64, f64) {
    let r = synth::render(track, SR, false);
    let a = analyze(&r.samples, SR).expect("a tempo");
    let bpm_err = (a.bpm / track.bpm - 1.0).abs() * 100.0;
    let f = f_measure(&r.beats, &a.beats, 0.07);
    if f < 0.95 {
        // Where the misses are: the estimated beats' offsets from the nearest reference.
        let offs: Vec<String> = a
            .beats
            .iter()
            .take(12)
            .map(|e| {
                let n = r
                    .beats
                    .iter()
                    .min_by(|x, y| (*x - e).abs().total_cmp(&(*y - e).abs()))
                    .copied()
                    .unwrap_or(0.0);
                format!("{:+.0}", (e - n) * 1000.0)
            })
            .collect();
        println!(
            "  first estimated beats vs reference (ms): {}; {} estimated, {} reference",
            offs.join(" "),
            a.beats.len(),
            r.beats.len()
        );
    }
    (bpm_err, f)
}

#[test]
fn known_tempi_from_70_to_180_bpm() {
    let mut worst_bpm: f64 = 0.0;
    let mut worst_f: f64 = 1.0;
    for (i, bpm) in [70.0, 84.0, 97.5, 110.0, 120.0, 128.0, 140.0, 155.0, 168.0, 180.0]
        .into_iter()
        .enumerate()
    {
        let track = Track {
            bpm,
            bars: 12,
            swing: [0.0, 0.2, 0.33][i % 3],
            noise: [0.0, 0.05, 0.15][(i / 3) % 3],
            intro_s: if i % 2 == 0 { 3.0 } else { 0.0 },
            seed: i as u64 + 1,
        };
        let (e, f) = check(&track);
        println!(
            "{bpm:6.1} BPM swing {:.2} noise {:.2} intro {:.0} s: tempo error {e:.3} %, F = {f:.3}",
            track.swing, track.noise, track.intro_s
        );
        worst_bpm = worst_bpm.max(e);
        worst_f = worst_f.min(f);
    }
    assert!(worst_bpm < 1.0, "worst tempo error {worst_bpm:.3} %");
    assert!(worst_f >= 0.9, "worst F-measure {worst_f:.3}");
}

#[test]
fn the_demo_music() {
    let r = synth::demo_music(SR);
    assert!((r.samples.len() as f64 / f64::from(SR) - 32.0).abs() < 1e-3, "32 s");
    let a = analyze(&r.samples, SR).expect("a tempo");
    println!(
        "demo music: {:.3} BPM, F = {:.3}",
        a.bpm,
        f_measure(&r.beats, &a.beats, 0.07)
    );
    assert!((a.bpm / 120.0 - 1.0).abs() < 0.01, "{} BPM", a.bpm);
    assert!(f_measure(&r.beats, &a.beats, 0.07) >= 0.9);
    // Its chords change every four beats and repeat every four bars: the
    // bar model must find bars of four, not of two, nor the progression's
    // two or four bars taken for one.
    assert_eq!(a.meter, 4, "downbeats {:?}", &a.downbeats[..4.min(a.downbeats.len())]);
    let bar_s = 4.0 * 0.5;
    // And they start on its bar lines (every 2 s from 0), not on beat 3,
    // where its bass plays the fifth: the per-beat phase cue took beat 3
    // (downbeats at 1, 3, 5 s); the bar kernel, which reads the harmonic
    // change over the whole bar, finds beat 1. This music is none of the
    // training songs' kind (the project's own synthesizer, not MMA).
    let off_bar = |t: f64| {
        let r = t.rem_euclid(bar_s);
        r.min(bar_s - r)
    };
    assert!(
        a.downbeats.iter().all(|&t| off_bar(t) < 0.07),
        "downbeats off the bar lines: {:?}",
        &a.downbeats[..4.min(a.downbeats.len())]
    );
    let apart = a
        .downbeats
        .windows(2)
        .filter(|w| (w[1] - w[0] - bar_s).abs() < 0.07)
        .count();
    assert!(
        apart + 1 >= a.downbeats.len() && a.downbeats.len() >= 14,
        "{} downbeats, {apart} of their spacings a bar of four",
        a.downbeats.len()
    );
}

/// The shipped demo music is what the synthesizer makes, and `chorus tempo`
/// finds its tempo and beats.
#[test]
fn the_shipped_demo_music_and_the_tempo_command() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/demo.wav");
    let (samples, rate) = chorus::music::wav::read(&path).unwrap_or_else(|e| panic!("{e}"));
    let made = synth::demo_music(rate);
    assert_eq!(
        samples.len(),
        made.samples.len(),
        "regenerate: chorus make-demo-music assets/demo.wav"
    );
    let worst = samples
        .iter()
        .zip(&made.samples)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    // 16-bit quantization (written ×32767, read ÷32768): under two steps.
    assert!(worst <= 2.0 / 32768.0, "differs from the synthesizer by {worst}");
    // It loops: the end flows into the start (the tails wrap), so the last
    // and first samples are close.
    assert!((samples[0] - samples[samples.len() - 1]).abs() < 0.2);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args(["tempo", "--json"])
        .arg(&path)
        .output()
        .expect("run chorus tempo");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let bpm = v["bpm"].as_f64().expect("bpm");
    assert!((bpm / 120.0 - 1.0).abs() < 0.01, "{bpm}");
    let beats: Vec<f64> = v["beats"]
        .as_array()
        .expect("beats")
        .iter()
        .filter_map(|b| b.as_f64())
        .collect();
    assert!(f_measure(&made.beats, &beats, 0.07) >= 0.9);
    // A file that is not music says so, and names it.
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args(["tempo"])
        .arg(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml"))
        .output()
        .expect("run");
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("Cargo.toml") && err.contains("cannot decode it as WAV, OGG Vorbis, MP3 or FLAC"),
        "{err}"
    );
}

/// The voices the grooves below are mixed from, added into `x` at `rate`
/// Hz.
struct Mix {
    x: Vec<f64>,
    rate: f64,
    noise: u64,
}

impl Mix {
    fn new(seconds: f64) -> Self {
        let rate = f64::from(SR);
        Mix {
            x: vec![0.0; (seconds * rate) as usize],
            rate,
            noise: 0x2545_f491_4f6c_dd1d,
        }
    }

    /// `f(s)` added from `t` s for `length` s.
    fn add(&mut self, t: f64, length: f64, mut f: impl FnMut(f64) -> f64) {
        let start = (t * self.rate) as usize;
        for k in 0..(length * self.rate) as usize {
            let v = f(k as f64 / self.rate);
            if let Some(x) = self.x.get_mut(start + k) {
                *x += v;
            }
        }
    }

    /// A kick: 55 Hz, falling off over 120 ms.
    fn kick(&mut self, t: f64, gain: f64) {
        self.add(t, 0.3, |s| {
            gain * (std::f64::consts::TAU * 55.0 * s).sin() * (-s / 0.12).exp()
        });
    }

    /// White noise falling off over `decay` s: a hi-hat (40 ms), a snare (100 ms).
    fn noise(&mut self, t: f64, gain: f64, decay: f64) {
        let mut n = self.noise;
        self.add(t, 2.0 * decay, |s| {
            n ^= n << 13;
            n ^= n >> 7;
            n ^= n << 17;
            let white = (n >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
            gain * white * (-s / decay).exp()
        });
        self.noise = n;
    }

    /// A triad of MIDI notes held for `length` s.
    fn chord(&mut self, t: f64, length: f64, notes: [i32; 3], gain: f64) {
        self.add(t, length, |s| {
            notes
                .iter()
                .map(|&n| gain * (std::f64::consts::TAU * 440.0 * 2f64.powf((f64::from(n) - 69.0) / 12.0) * s).sin())
                .sum()
        });
    }

    fn samples(self) -> Vec<f32> {
        self.x.into_iter().map(|v| v as f32).collect()
    }
}

/// Each bar's triad (C, F, G, Am), repeated.
const CHORDS: [[i32; 3]; 4] = [[60, 64, 67], [65, 69, 72], [67, 71, 74], [69, 72, 76]];

/// A groove whose loudest onsets are between the beats: a kick on each
/// beat, a hi-hat much louder on each off-beat, chords changing on the
/// bar lines (C, F, G, Am, repeated). The tracker follows the hi-hats;
/// the analysis must move its beats onto the kicks, where the bars are.
fn offbeat_groove(bpm: f64, bars: usize) -> (Vec<f32>, Vec<f64>) {
    let beat_s = 60.0 / bpm;
    let beats: Vec<f64> = (0..4 * bars).map(|i| 0.5 + i as f64 * beat_s).collect();
    let mut mix = Mix::new(0.5 + (4 * bars) as f64 * beat_s + 1.0);
    for (i, &t) in beats.iter().enumerate() {
        mix.kick(t, 0.15);
        mix.noise(t + beat_s / 2.0, 1.0, 0.04);
        if i % 4 == 0 {
            mix.chord(t, 4.0 * beat_s, CHORDS[(i / 4) % CHORDS.len()], 0.06);
        }
    }
    (mix.samples(), beats)
}

/// A slow ballad: bars of four quarter notes, a kick on beats 1 and 3, a
/// snare on 2 and 4, a hi-hat on every eighth as loud as the drums and a
/// chord on each eighth (the piano's repeated eighths), the chords
/// changing on the bar lines. The eighths are what the onsets say; the
/// bars say the quarters.
fn ballad(bpm: f64, bars: usize) -> (Vec<f32>, Vec<f64>) {
    let beat_s = 60.0 / bpm;
    let beats: Vec<f64> = (0..4 * bars).map(|i| 0.5 + i as f64 * beat_s).collect();
    let mut mix = Mix::new(0.5 + (4 * bars) as f64 * beat_s + 1.0);
    for (i, &t) in beats.iter().enumerate() {
        if i % 2 == 0 {
            mix.kick(t, 0.3);
        } else {
            mix.noise(t, 0.3, 0.1);
        }
        let chord = CHORDS[(i / 4) % CHORDS.len()];
        for half in [0.0, beat_s / 2.0] {
            mix.noise(t + half, 0.3, 0.04);
            mix.chord(t + half, beat_s / 2.0, chord, 0.05);
        }
    }
    (mix.samples(), beats)
}

#[test]
fn beats_tracked_between_the_kicks_are_moved_onto_them() {
    use chorus::music::tempo::bar_features;
    for bpm in [96.0, 112.0] {
        let (samples, notated) = offbeat_groove(bpm, 16);
        let f = bar_features(&samples, SR).expect("beats");
        let on_leveled = f_measure(&notated, &f.leveled, 0.07);
        let a = analyze(&samples, SR).expect("a beat map");
        let on_beats = f_measure(&notated, &a.beats, 0.07);
        println!(
            "{bpm} BPM: F {on_leveled:.3} as tracked, {on_beats:.3} placed (moved: {})",
            f.moved
        );
        assert!(
            on_leveled < 0.2,
            "the groove is meant to carry the tracker onto the hi-hats: F {on_leveled:.3}"
        );
        assert!(
            f.moved && on_beats >= 0.9,
            "beats left on the off-beats: F {on_beats:.3}"
        );
        // And the bars, read from the moved beats, start on the chords.
        let bar_lines: Vec<f64> = notated.iter().step_by(4).copied().collect();
        let down = f_measure(&bar_lines, &a.downbeats, 0.07);
        assert!(
            a.meter == 4 && down >= 0.9,
            "bars of {} beats, downbeat F {down:.3}",
            a.meter
        );
    }
}

/// The landed level (before it asked how bar-like each grid is) kept the
/// eighths at 52 and 56 BPM and halved them from 60; both keep them at 48.
#[test]
fn a_ballad_tracked_in_eighths_is_halved_onto_its_quarters() {
    use chorus::music::tempo::bar_features;
    for bpm in [52.0, 56.0, 64.0, 72.0] {
        let (samples, notated) = ballad(bpm, 16);
        let f = bar_features(&samples, SR).expect("beats");
        let mut gaps: Vec<f64> = f.found.windows(2).map(|w| w[1] - w[0]).collect();
        gaps.sort_by(f64::total_cmp);
        let tracked = gaps[gaps.len() / 2] * bpm / 60.0;
        let a = analyze(&samples, SR).expect("a beat map");
        let on_beats = f_measure(&notated, &a.beats, 0.07);
        let bar_lines: Vec<f64> = notated.iter().step_by(4).copied().collect();
        let down = f_measure(&bar_lines, &a.downbeats, 0.07);
        println!(
            "{bpm} BPM: tracked {tracked:.3} beats apart, level {:?}, beat F {on_beats:.3}, bars of {}, downbeat F {down:.3}",
            f.level, a.meter
        );
        assert!(
            (tracked - 0.5).abs() < 0.025,
            "the ballad is meant to carry the tracker onto its eighths: {tracked:.3} beats apart"
        );
        assert!(
            f.level == chorus::music::bar_model::Level::Halve && on_beats >= 0.9,
            "the eighths kept: level {:?}, beat F {on_beats:.3}",
            f.level
        );
        assert!(a.meter == 4 && down >= 0.9, "bars of {}, downbeat F {down:.3}", a.meter);
    }
}

/// A dance groove whose tempo jumps by a fifth halfway (the held-out
/// sets' jump, +20 %): the kick on the tresillo (eighths 1, 4 and 7 of
/// the bar, 3 + 3 + 2), a snare on 2 and 4, a hi-hat on every eighth, the
/// chords changing on the bar lines. The notated beats, and the time of
/// the jump.
fn jump_groove(bpm: f64, bars: usize) -> (Vec<f32>, Vec<f64>, f64) {
    let mut beats = Vec::new();
    let mut bar_starts = Vec::new();
    let mut t = 0.5;
    let mut jump = t;
    for bar in 0..bars {
        if bar == bars / 2 {
            jump = t;
        }
        let beat_s = 60.0 / if bar < bars / 2 { bpm } else { 1.2 * bpm };
        bar_starts.push((t, beat_s, CHORDS[bar % CHORDS.len()]));
        beats.extend((0..4).map(|k| t + k as f64 * beat_s));
        t += 4.0 * beat_s;
    }
    let mut mix = Mix::new(t + 1.0);
    for (start, beat_s, chord) in bar_starts {
        mix.chord(start, 4.0 * beat_s, chord, 0.04);
        for eighth in 0..8 {
            let at = start + eighth as f64 * beat_s / 2.0;
            if [0, 3, 6].contains(&eighth) {
                mix.kick(at, 0.3);
            }
            if [2, 6].contains(&eighth) {
                mix.noise(at, 0.2, 0.1);
            }
            mix.noise(at, 0.06, 0.03);
        }
    }
    (mix.samples(), beats, jump)
}

/// The beat map follows a jump at the beat's level (issue 17, item 1).
/// This groove is followed with the local comb's three multiples too: the
/// songs that three multiples lost after a jump were MMA grooves
/// (docs/results.md, section i, the sixteenth round), and this test guards
/// the following, not the fourth multiple.
#[test]
fn a_tempo_jump_of_a_fifth_is_followed_at_the_beat() {
    for bpm in [96.0, 110.0, 124.0] {
        let (samples, notated, jump) = jump_groove(bpm, 24);
        let a = analyze(&samples, SR).expect("a beat map");
        // From 4 s after the jump (the local tempo is read over 8 s).
        let after = |beats: &[f64]| -> Vec<f64> { beats.iter().copied().filter(|&t| t >= jump + 4.0).collect() };
        let f = f_measure(&after(&notated), &after(&a.beats), 0.07);
        let mut gaps: Vec<f64> = after(&a.beats).windows(2).map(|w| w[1] - w[0]).collect();
        gaps.sort_by(f64::total_cmp);
        let found_bpm = gaps.get(gaps.len() / 2).map_or(0.0, |g| 60.0 / g);
        println!(
            "{bpm} BPM jumping to {:.1}: after the jump F {f:.3}, {found_bpm:.1} BPM",
            1.2 * bpm
        );
        assert!(
            f >= 0.9 && (found_bpm / (1.2 * bpm) - 1.0).abs() < 0.04,
            "{bpm} BPM jumping to {:.1}: after the jump F {f:.3} at {found_bpm:.1} BPM",
            1.2 * bpm
        );
    }
}
