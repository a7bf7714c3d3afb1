//! The bar model: the beats' level (the tracked beats kept, halved or
//! doubled: a score per change, [`level`]), their place (left, or moved
//! onto the points between them where they were tracked on the off-beats:
//! [`offbeat`]), where a song's bars start (a cue per beat, and for a bar
//! of four a kernel over the bar) and how many of those beats, 2 to 6,
//! they hold (a score per length), all linear over features of the song's
//! beats, the weights learned by scripts/beats/train_bars.py (`--write`
//! rewrites [`HALVE_WEIGHTS`], [`DOUBLE_WEIGHTS`], [`LEVEL_MARGIN`],
//! [`OFFBEAT_WEIGHTS`], [`OFFBEAT_MARGIN`], [`PHASE_WEIGHTS`],
//! [`KERNEL_WEIGHTS`], [`WEIGHTS`] and the lines below).
//!
//! TRAINED: 577 training songs (125 styles of dev, dev2 and the library grooves, 74 left out: no bar length reaches F 0.8),
//! TRAINED: labels 2 beats: 24, 3 beats: 67, 4 beats: 483, 6 beats: 3;
//! TRAINED: bar length right on 0.945 after fitting, 0.943 with 4 folds of styles left out;
//! TRAINED: phase cue: the bar's first beat leads 0.672 of bars with styles left out (the hand-set cue 0.623);
//! TRAINED: bar kernel: the phase of a bar of 4 right on 0.971 of 482 songs with styles left out (the per-beat cue 0.774);
//! TRAINED: level: 593 songs (keep 450, halve 88, double 55), right on 528 with 4 folds of styles left out (kept as tracked: 450), margin 0.0;
//! TRAINED: off-beats: 495 songs (25 tracked on the off-beats), 13 moved rightly and 2 wrongly with 4 folds of styles left out, margin 3.0.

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
    0.620264,  // harmonic change contrast
    1.020518,  // bass onset contrast
    0.552750,  // onset contrast
    0.543971,  // half-bar share
    -0.528446, // log2(bar s / 2)
    -0.207212, // log2(bar s / 2)^2
    -0.385128, // bar of 2
    0.348670,  // bar of 3
    1.576138,  // bar of 4
    -0.501046, // bar of 5
    -1.038634, // bar of 6
    0.124470,  // log2(beat s / 0.5) at a bar of 2
    0.081627,  // onset between beats (log ratio) at a bar of 2
    0.373725,  // bars led by their harmonic change
    0.392795,  // bars led by their bass onset
    0.701090,  // harmonic change over half a bar, contrast
    0.979312,  // harmonic change over half a bar, best phase's contrast
    -0.246068, // bar of 2: alternate bars' harmonic change
    0.103181,  // bar of 2: alternate bars' bass onset
    0.081620,  // bar of 2: alternate bars' onset
    0.410115,  // bar of 2: alternate bars' phase cue
    0.185162,  // bar of 2: alternate bars' harmonic change over two beats
    0.040796,  // bar of 3: alternate bars' harmonic change
    0.350192,  // bar of 3: alternate bars' bass onset
    -0.134361, // bar of 3: alternate bars' onset
    -0.146142, // bar of 3: alternate bars' phase cue
    -0.004862, // bar of 3: alternate bars' harmonic change over two beats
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
    -0.201313, // harmonic change, beat before
    -0.224692, // bass onset, beat before
    0.154753,  // onset, beat before
    0.339241,  // harmonic change
    0.420933,  // bass onset
    0.176474,  // onset
    -0.179751, // harmonic change, beat after
    -0.321854, // bass onset, beat after
    -0.048241, // onset, beat after
    0.445040,  // harmonic change over two beats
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
    6.048789,  // beat -2: harmonic change
    -0.393824, // beat -2: bass onset
    0.090866,  // beat -2: onset
    -4.237567, // beat -2: harmonic change over two beats
    3.603903,  // beat -2: harmonic change over a bar
    8.889018,  // beat -1: harmonic change
    -2.489742, // beat -1: bass onset
    -6.321808, // beat -1: onset
    13.850534, // beat -1: harmonic change over two beats
    9.612549,  // beat -1: harmonic change over a bar
    6.622663,  // beat: harmonic change
    -2.003710, // beat: bass onset
    -4.624511, // beat: onset
    7.625582,  // beat: harmonic change over two beats
    10.276289, // beat: harmonic change over a bar
    4.597716,  // beat +1: harmonic change
    -3.749871, // beat +1: bass onset
    -5.087539, // beat +1: onset
    6.565118,  // beat +1: harmonic change over two beats
    11.016386, // beat +1: harmonic change over a bar
    -0.507557, // beat +2: harmonic change
    -2.864523, // beat +2: bass onset
    -5.392386, // beat +2: onset
    8.119818,  // beat +2: harmonic change over two beats
    7.287735,  // beat +2: harmonic change over a bar
    -4.075982, // beat +3: harmonic change
    -0.904490, // beat +3: bass onset
    1.394993,  // beat +3: onset
    -7.465450, // beat +3: harmonic change over two beats
    0.849863,  // beat +3: harmonic change over a bar
];

/// How much the kernel says that a bar of [`KERNEL_LENGTH`] starts at the
/// beat whose neighbourhood is `window` (one row per [`KERNEL_OFFSETS`],
/// zeros past either end of the song).
pub fn kernel_score(window: &[[f64; KERNEL_INPUTS]; KERNEL_OFFSETS.len()]) -> f64 {
    dot(window.as_flattened(), &KERNEL_WEIGHTS)
}

/// How much a beat's cues say that a bar starts on it.
pub fn phase_score(inputs: &[f64; PHASE_INPUTS]) -> f64 {
    dot(inputs, &PHASE_WEIGHTS)
}

/// A candidate's score: the higher, the likelier its bar length.
pub fn score(features: &[f64; FEATURES]) -> f64 {
    dot(features, &WEIGHTS)
}

/// The linear score of `features` under `weights`.
fn dot(features: &[f64], weights: &[f64]) -> f64 {
    features.iter().zip(weights).map(|(f, w)| f * w).sum()
}

/// Features of the beats' level, weighed once per song before the bars
/// (see `tempo::level_features`).
pub const LEVEL_FEATURES: usize = 24;

/// What each level feature is: the harmony's periodicity (the harmonic
/// change over each span of beats at the span's best phase), how every
/// other tracked beat differs from the beats between in each cue (and
/// every other beat of the halved beats), how bar-like the beats are at
/// each level (the bar model's best score, the bar kernel's best phase),
/// how regularly the music repeats at half the tracked beat, the tempo.
pub const LEVEL_FEATURE_NAMES: [&str; LEVEL_FEATURES] = [
    "harmonic change over 2 beats, best phase",
    "harmonic change over 3 beats, best phase",
    "harmonic change over 4 beats, best phase",
    "harmonic change over 5 beats, best phase",
    "harmonic change over 6 beats, best phase",
    "harmonic change over 7 beats, best phase",
    "harmonic change over 8 beats, best phase",
    "harmonic change, alternate beats' contrast (size)",
    "bass onset, alternate beats' contrast (size)",
    "onset, alternate beats' contrast (size)",
    "harmonic change, halved beats' alternate contrast (size)",
    "bass onset, halved beats' alternate contrast (size)",
    "onset, halved beats' alternate contrast (size)",
    "bar model's best score, kept",
    "bar kernel's best phase, kept",
    "bar model's best score, halved",
    "bar kernel's best phase, halved",
    "bar model's best score, doubled",
    "bar kernel's best phase, doubled",
    "bass onset repeats at half the beat",
    "onset repeats at half the beat",
    "harmonic change repeats at half the beat",
    "log2(beat s / 0.5)",
    "bias",
];

/// The learned score of halving the tracked beats (their eighths were
/// tracked: every other one is the beat), against 0 for keeping them, in
/// the order of [`LEVEL_FEATURE_NAMES`].
pub const HALVE_WEIGHTS: [f64; LEVEL_FEATURES] = [
    -0.463918, // harmonic change over 2 beats, best phase
    -3.466202, // harmonic change over 3 beats, best phase
    -0.936097, // harmonic change over 4 beats, best phase
    -3.352461, // harmonic change over 5 beats, best phase
    -1.820307, // harmonic change over 6 beats, best phase
    -1.396614, // harmonic change over 7 beats, best phase
    0.134899,  // harmonic change over 8 beats, best phase
    1.099584,  // harmonic change, alternate beats' contrast (size)
    -0.348231, // bass onset, alternate beats' contrast (size)
    0.388354,  // onset, alternate beats' contrast (size)
    -0.086415, // harmonic change, halved beats' alternate contrast (size)
    -0.193277, // bass onset, halved beats' alternate contrast (size)
    0.197178,  // onset, halved beats' alternate contrast (size)
    -0.138954, // bar model's best score, kept
    -0.204664, // bar kernel's best phase, kept
    0.087498,  // bar model's best score, halved
    0.059592,  // bar kernel's best phase, halved
    -0.030490, // bar model's best score, doubled
    -0.048148, // bar kernel's best phase, doubled
    -1.430476, // bass onset repeats at half the beat
    -2.214104, // onset repeats at half the beat
    1.475079,  // harmonic change repeats at half the beat
    -1.247433, // log2(beat s / 0.5)
    2.181719,  // bias
];

/// The learned score of doubling them (their half notes were tracked: a
/// beat falls halfway between each two), against 0 for keeping them.
pub const DOUBLE_WEIGHTS: [f64; LEVEL_FEATURES] = [
    0.179622,  // harmonic change over 2 beats, best phase
    0.634589,  // harmonic change over 3 beats, best phase
    -0.495613, // harmonic change over 4 beats, best phase
    2.691475,  // harmonic change over 5 beats, best phase
    0.629475,  // harmonic change over 6 beats, best phase
    0.431852,  // harmonic change over 7 beats, best phase
    -0.073505, // harmonic change over 8 beats, best phase
    0.918483,  // harmonic change, alternate beats' contrast (size)
    0.029289,  // bass onset, alternate beats' contrast (size)
    0.060580,  // onset, alternate beats' contrast (size)
    -0.358345, // harmonic change, halved beats' alternate contrast (size)
    -0.354402, // bass onset, halved beats' alternate contrast (size)
    0.106829,  // onset, halved beats' alternate contrast (size)
    -0.187598, // bar model's best score, kept
    -0.033684, // bar kernel's best phase, kept
    -0.047401, // bar model's best score, halved
    0.055862,  // bar kernel's best phase, halved
    -0.149480, // bar model's best score, doubled
    0.343389,  // bar kernel's best phase, doubled
    1.733089,  // bass onset repeats at half the beat
    -0.226488, // onset repeats at half the beat
    3.174349,  // harmonic change repeats at half the beat
    0.781162,  // log2(beat s / 0.5)
    -2.857631, // bias
];

/// How much more than keeping the tracked beats a change of level must
/// score (chosen by the training's cross-validation).
pub const LEVEL_MARGIN: f64 = 0.0;

/// The beats' level the analysis goes on with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Level {
    /// The tracked beats.
    Keep,
    /// Every other tracked beat.
    Halve,
    /// The tracked beats and the points halfway between them.
    Double,
    /// Every third tracked beat: a halving of beats whose onsets group in
    /// threes (the triplets of a 12/8 feel tracked). [`level`] never
    /// gives it; `tempo` turns a halving into it.
    Third,
}

/// The level scored highest, keeping the tracked beats unless a change
/// beats them by [`LEVEL_MARGIN`].
pub fn level(features: &[f64; LEVEL_FEATURES]) -> Level {
    let (halve, double) = (dot(features, &HALVE_WEIGHTS), dot(features, &DOUBLE_WEIGHTS));
    if halve.max(double) <= LEVEL_MARGIN {
        Level::Keep
    } else if halve >= double {
        Level::Halve
    } else {
        Level::Double
    }
}

/// Features of the beats' place, weighed once per song after the level
/// (see `tempo::offbeat_features`).
pub const OFFBEAT_FEATURES: usize = 5;

/// What each feature of the beats' place is: the points halfway between
/// the beats against the beats.
pub const OFFBEAT_FEATURE_NAMES: [&str; OFFBEAT_FEATURES] = [
    "share of beats the point after has the stronger bass onset",
    "share of beats the point after has the stronger onset",
    "bar model's best score, points between less beats",
    "bar kernel's best phase, points between less beats",
    "bias",
];

/// The learned score of moving the beats onto the points halfway between
/// them (they were tracked on the off-beats), against 0 for leaving them,
/// in the order of [`OFFBEAT_FEATURE_NAMES`].
pub const OFFBEAT_WEIGHTS: [f64; OFFBEAT_FEATURES] = [
    3.872152,  // share of beats the point after has the stronger bass onset
    3.923856,  // share of beats the point after has the stronger onset
    0.808027,  // bar model's best score, points between less beats
    0.600670,  // bar kernel's best phase, points between less beats
    -2.406120, // bias
];

/// How much the move must score (chosen by the training's
/// cross-validation).
pub const OFFBEAT_MARGIN: f64 = 3.0;

/// Whether the beats were tracked on the off-beats: the move onto the
/// points between them scores above [`OFFBEAT_MARGIN`].
pub fn offbeat(features: &[f64; OFFBEAT_FEATURES]) -> bool {
    dot(features, &OFFBEAT_WEIGHTS) > OFFBEAT_MARGIN
}
