//! The bar model: where a song's bars start (a cue per beat) and how many
//! tracked beats, 2 to 6, they hold (a score per length), both linear
//! over features of the song's beats, the weights learned by
//! scripts/beats/train_bars.py (`--write` rewrites [`PHASE_WEIGHTS`],
//! [`WEIGHTS`] and the lines below).
//!
//! TRAINED: 272 training songs (23 styles of dev and dev2, 64 left out: no bar length reaches F 0.8),
//! TRAINED: labels 2 beats: 46, 3 beats: 56, 4 beats: 170;
//! TRAINED: bar length right on 0.860 after fitting, 0.816 with 4 folds of styles left out;
//! TRAINED: phase cue: the bar's first beat leads 0.747 of bars with styles left out (the hand-set cue 0.687).

/// Features per bar length.
pub const FEATURES: usize = 17;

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
];

/// The learned weights, in the order of [`FEATURE_NAMES`].
pub const WEIGHTS: [f64; FEATURES] = [
    0.395711,  // harmonic change contrast
    0.618593,  // bass onset contrast
    0.764678,  // onset contrast
    -0.033683, // half-bar share
    -1.156951, // log2(bar s / 2)
    -0.422540, // log2(bar s / 2)^2
    0.250955,  // bar of 2
    0.241132,  // bar of 3
    1.126373,  // bar of 4
    -0.535371, // bar of 5
    -1.083089, // bar of 6
    0.556783,  // log2(beat s / 0.5) at a bar of 2
    0.483928,  // onset between beats (log ratio) at a bar of 2
    0.555815,  // bars led by their harmonic change
    0.886771,  // bars led by their bass onset
    0.771552,  // harmonic change over half a bar, contrast
    1.237191,  // harmonic change over half a bar, best phase's contrast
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
    -0.381625, // harmonic change, beat before
    -0.107656, // bass onset, beat before
    0.051433,  // onset, beat before
    0.398670,  // harmonic change
    0.413172,  // bass onset
    0.332697,  // onset
    -0.174662, // harmonic change, beat after
    -0.352146, // bass onset, beat after
    -0.299101, // onset, beat after
    0.487327,  // harmonic change over two beats
];

/// How much a beat's cues say that a bar starts on it.
pub fn phase_score(inputs: &[f64; PHASE_INPUTS]) -> f64 {
    inputs.iter().zip(&PHASE_WEIGHTS).map(|(f, w)| f * w).sum()
}

/// A candidate's score: the higher, the likelier its bar length.
pub fn score(features: &[f64; FEATURES]) -> f64 {
    features.iter().zip(&WEIGHTS).map(|(f, w)| f * w).sum()
}
