//! The bar model: where a song's bars start (a cue per beat, and for a
//! bar of four a kernel over the bar) and how many tracked beats, 2 to 6,
//! they hold (a score per length), all linear over features of the song's
//! beats, the weights learned by scripts/beats/train_bars.py (`--write`
//! rewrites [`PHASE_WEIGHTS`], [`KERNEL_WEIGHTS`], [`WEIGHTS`] and the
//! lines below).
//!
//! TRAINED: 469 training songs (110 styles of dev, dev2 and the library grooves, 182 left out: no bar length reaches F 0.8),
//! TRAINED: labels 2 beats: 50, 3 beats: 64, 4 beats: 352, 6 beats: 3;
//! TRAINED: bar length right on 0.896 after fitting, 0.868 with 4 folds of styles left out;
//! TRAINED: phase cue: the bar's first beat leads 0.665 of bars with styles left out (the hand-set cue 0.628);
//! TRAINED: bar kernel: the phase of a bar of 4 right on 0.974 of 352 songs with styles left out (the per-beat cue 0.761).

/// Features per bar length.
pub const FEATURES: usize = 27;

/// What each feature is (see `tempo::candidates`).
pub const FEATURE_NAMES: [&str; FEATURES] = [
    "harmonic change contrast",
    "bass onset contrast",
    "onset contrast",
    "half-bar share",
    "log2(bar s / 2)",
    "log2(bar s / 2)^2",
    "bar of 2",
    "bar of 3",
    "bar of 4",
    "bar of 5",
    "bar of 6",
    "log2(beat s / 0.5) at a bar of 2",
    "onset between beats (log ratio) at a bar of 2",
    "bars led by their harmonic change",
    "bars led by their bass onset",
    "harmonic change over half a bar, contrast",
    "harmonic change over half a bar, best phase's contrast",
    "bar of 2: alternate bars' harmonic change",
    "bar of 2: alternate bars' bass onset",
    "bar of 2: alternate bars' onset",
    "bar of 2: alternate bars' phase cue",
    "bar of 2: alternate bars' harmonic change over two beats",
    "bar of 3: alternate bars' harmonic change",
    "bar of 3: alternate bars' bass onset",
    "bar of 3: alternate bars' onset",
    "bar of 3: alternate bars' phase cue",
    "bar of 3: alternate bars' harmonic change over two beats",
];

/// The learned weights, in the order of [`FEATURE_NAMES`].
pub const WEIGHTS: [f64; FEATURES] = [
    0.657538,  // harmonic change contrast
    1.035992,  // bass onset contrast
    0.428887,  // onset contrast
    0.321657,  // half-bar share
    -0.872980, // log2(bar s / 2)
    -0.546474, // log2(bar s / 2)^2
    0.011242,  // bar of 2
    0.230680,  // bar of 3
    1.306062,  // bar of 4
    -0.530410, // bar of 5
    -1.017574, // bar of 6
    0.507522,  // log2(beat s / 0.5) at a bar of 2
    0.267690,  // onset between beats (log ratio) at a bar of 2
    0.534793,  // bars led by their harmonic change
    0.661533,  // bars led by their bass onset
    0.640684,  // harmonic change over half a bar, contrast
    1.225489,  // harmonic change over half a bar, best phase's contrast
    -0.343627, // bar of 2: alternate bars' harmonic change
    0.231632,  // bar of 2: alternate bars' bass onset
    0.218595,  // bar of 2: alternate bars' onset
    0.337783,  // bar of 2: alternate bars' phase cue
    0.053851,  // bar of 2: alternate bars' harmonic change over two beats
    -0.049951, // bar of 3: alternate bars' harmonic change
    0.381165,  // bar of 3: alternate bars' bass onset
    -0.192024, // bar of 3: alternate bars' onset
    -0.123483, // bar of 3: alternate bars' phase cue
    -0.055255, // bar of 3: alternate bars' harmonic change over two beats
];

/// Inputs of the phase cue per beat.
pub const PHASE_INPUTS: usize = 10;

/// What each phase input is (z-scores over the song; see
/// `tempo::BeatCues::phase_inputs`).
pub const PHASE_INPUT_NAMES: [&str; PHASE_INPUTS] = [
    "harmonic change, beat before",
    "bass onset, beat before",
    "onset, beat before",
    "harmonic change",
    "bass onset",
    "onset",
    "harmonic change, beat after",
    "bass onset, beat after",
    "onset, beat after",
    "harmonic change over two beats",
];

/// The learned weights of the phase cue, in the order of
/// [`PHASE_INPUT_NAMES`].
pub const PHASE_WEIGHTS: [f64; PHASE_INPUTS] = [
    -0.250613, // harmonic change, beat before
    -0.255022, // bass onset, beat before
    0.166805,  // onset, beat before
    0.333016,  // harmonic change
    0.415061,  // bass onset
    0.154732,  // onset
    -0.208148, // harmonic change, beat after
    -0.276896, // bass onset, beat after
    -0.057516, // onset, beat after
    0.444076,  // harmonic change over two beats
];

/// The bar length whose phase has its own cue, a kernel over the whole
/// bar and its neighbours ([`KERNEL_WEIGHTS`]): the bar of four, where the
/// per-beat cue most often started the bar on beat 3 (34 of its 60 misses
/// of the phase at the right length on the held-out sets; docs/results.md,
/// section i).
pub const KERNEL_LENGTH: usize = 4;

/// The beats the kernel reads, relative to the beat it scores.
pub const KERNEL_OFFSETS: [isize; 6] = [-2, -1, 0, 1, 2, 3];

/// Inputs of the kernel per beat read.
pub const KERNEL_INPUTS: usize = 5;

/// What each kernel input is (z-scores over the song; see
/// `tempo::BeatCues::kernel_inputs`).
pub const KERNEL_INPUT_NAMES: [&str; KERNEL_INPUTS] = [
    "harmonic change",
    "bass onset",
    "onset",
    "harmonic change over two beats",
    "harmonic change over a bar",
];

/// The learned weights of the kernel, offset by offset (in the order of
/// [`KERNEL_OFFSETS`]), each offset's inputs in the order of
/// [`KERNEL_INPUT_NAMES`]. Fitted as a choice among the bar's phases (a
/// softmax over the mean kernel cue at each phase), not beat by beat.
pub const KERNEL_WEIGHTS: [f64; KERNEL_OFFSETS.len() * KERNEL_INPUTS] = [
    5.013457,   // beat -2: harmonic change
    1.171510,   // beat -2: bass onset
    1.345503,   // beat -2: onset
    -4.783408,  // beat -2: harmonic change over two beats
    6.533731,   // beat -2: harmonic change over a bar
    3.318820,   // beat -1: harmonic change
    1.267993,   // beat -1: bass onset
    -0.898245,  // beat -1: onset
    16.617901,  // beat -1: harmonic change over two beats
    13.471119,  // beat -1: harmonic change over a bar
    6.134680,   // beat: harmonic change
    -0.778686,  // beat: bass onset
    -3.409870,  // beat: onset
    7.857187,   // beat: harmonic change over two beats
    9.757094,   // beat: harmonic change over a bar
    2.924726,   // beat +1: harmonic change
    -2.265982,  // beat +1: bass onset
    -3.232439,  // beat +1: onset
    7.032251,   // beat +1: harmonic change over two beats
    11.302599,  // beat +1: harmonic change over a bar
    -0.081778,  // beat +2: harmonic change
    -1.522274,  // beat +2: bass onset
    -5.650996,  // beat +2: onset
    8.318003,   // beat +2: harmonic change over two beats
    4.201860,   // beat +2: harmonic change over a bar
    -0.436303,  // beat +3: harmonic change
    -3.408578,  // beat +3: bass onset
    -1.959606,  // beat +3: onset
    -10.568751, // beat +3: harmonic change over two beats
    -2.872712,  // beat +3: harmonic change over a bar
];

/// How much the kernel says that a bar of [`KERNEL_LENGTH`] starts at the
/// beat whose neighbourhood is `window` (one row per [`KERNEL_OFFSETS`],
/// zeros past either end of the song).
pub fn kernel_score(window: &[[f64; KERNEL_INPUTS]; KERNEL_OFFSETS.len()]) -> f64 {
    window.iter().flatten().zip(&KERNEL_WEIGHTS).map(|(f, w)| f * w).sum()
}

/// How much a beat's cues say that a bar starts on it.
pub fn phase_score(inputs: &[f64; PHASE_INPUTS]) -> f64 {
    inputs.iter().zip(&PHASE_WEIGHTS).map(|(f, w)| f * w).sum()
}

/// A candidate's score: the higher, the likelier its bar length.
pub fn score(features: &[f64; FEATURES]) -> f64 {
    features.iter().zip(&WEIGHTS).map(|(f, w)| f * w).sum()
}
