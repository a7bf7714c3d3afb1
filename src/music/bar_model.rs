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
//! TRAINED: 569 training songs (125 styles of dev, dev2 and the library grooves, 82 left out: no bar length reaches F 0.8),
//! TRAINED: labels 2 beats: 36, 3 beats: 67, 4 beats: 463, 6 beats: 3;
//! TRAINED: bar length right on 0.921 after fitting, 0.903 with 4 folds of styles left out;
//! TRAINED: phase cue: the bar's first beat leads 0.676 of bars with styles left out (the hand-set cue 0.624);
//! TRAINED: bar kernel: the phase of a bar of 4 right on 0.983 of 461 songs with styles left out (the per-beat cue 0.774);
//! TRAINED: level: 593 songs (keep 450, halve 88, double 55), right on 502 with 4 folds of styles left out (kept as tracked: 450), margin 0.0;
//! TRAINED: off-beats: 547 songs (36 tracked on the off-beats), 20 moved rightly and 5 wrongly with 4 folds of styles left out, margin 3.0.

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
    0.691719,  // harmonic change contrast
    1.084025,  // bass onset contrast
    0.476708,  // onset contrast
    0.480439,  // half-bar share
    -0.619317, // log2(bar s / 2)
    -0.259144, // log2(bar s / 2)^2
    -0.272717, // bar of 2
    0.318221,  // bar of 3
    1.478188,  // bar of 4
    -0.499332, // bar of 5
    -1.024360, // bar of 6
    0.223710,  // log2(beat s / 0.5) at a bar of 2
    0.174984,  // onset between beats (log ratio) at a bar of 2
    0.338900,  // bars led by their harmonic change
    0.389107,  // bars led by their bass onset
    0.661923,  // harmonic change over half a bar, contrast
    0.952702,  // harmonic change over half a bar, best phase's contrast
    -0.220990, // bar of 2: alternate bars' harmonic change
    0.073051,  // bar of 2: alternate bars' bass onset
    0.238034,  // bar of 2: alternate bars' onset
    0.423287,  // bar of 2: alternate bars' phase cue
    0.245466,  // bar of 2: alternate bars' harmonic change over two beats
    0.027608,  // bar of 3: alternate bars' harmonic change
    0.359907,  // bar of 3: alternate bars' bass onset
    -0.155539, // bar of 3: alternate bars' onset
    -0.128140, // bar of 3: alternate bars' phase cue
    -0.013536, // bar of 3: alternate bars' harmonic change over two beats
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
    -0.201361, // harmonic change, beat before
    -0.240860, // bass onset, beat before
    0.156355,  // onset, beat before
    0.334358,  // harmonic change
    0.421359,  // bass onset
    0.167761,  // onset
    -0.175037, // harmonic change, beat after
    -0.318888, // bass onset, beat after
    -0.052029, // onset, beat after
    0.452047,  // harmonic change over two beats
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
    5.654330,  // beat -2: harmonic change
    -0.944406, // beat -2: bass onset
    0.132384,  // beat -2: onset
    -4.005746, // beat -2: harmonic change over two beats
    4.046158,  // beat -2: harmonic change over a bar
    8.856134,  // beat -1: harmonic change
    -1.266676, // beat -1: bass onset
    -4.950118, // beat -1: onset
    13.025249, // beat -1: harmonic change over two beats
    9.621644,  // beat -1: harmonic change over a bar
    6.719289,  // beat: harmonic change
    -1.807577, // beat: bass onset
    -4.626006, // beat: onset
    8.360936,  // beat: harmonic change over two beats
    10.956974, // beat: harmonic change over a bar
    4.926654,  // beat +1: harmonic change
    -3.272930, // beat +1: bass onset
    -4.564320, // beat +1: onset
    7.003865,  // beat +1: harmonic change over two beats
    10.887253, // beat +1: harmonic change over a bar
    0.186424,  // beat +2: harmonic change
    -1.735328, // beat +2: bass onset
    -4.960520, // beat +2: onset
    8.342183,  // beat +2: harmonic change over two beats
    6.891144,  // beat +2: harmonic change over a bar
    -3.276945, // beat +3: harmonic change
    -2.025422, // beat +3: bass onset
    0.257065,  // beat +3: onset
    -6.208517, // beat +3: harmonic change over two beats
    0.940781,  // beat +3: harmonic change over a bar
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
pub const LEVEL_FEATURES: usize = 21;

/// What each level feature is: the harmony's periodicity (the harmonic
/// change over each span of beats at the span's best phase), how every
/// other tracked beat differs from the beats between in each cue (and
/// every other beat of the halved beats), how bar-like the beats are at
/// each level (the bar model's best score, the bar kernel's best phase),
/// the tempo.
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
    "log2(beat s / 0.5)",
    "bias",
];

/// The learned score of halving the tracked beats (their eighths were
/// tracked: every other one is the beat), against 0 for keeping them, in
/// the order of [`LEVEL_FEATURE_NAMES`].
pub const HALVE_WEIGHTS: [f64; LEVEL_FEATURES] = [
    -0.551665, // harmonic change over 2 beats, best phase
    -3.373405, // harmonic change over 3 beats, best phase
    -0.835003, // harmonic change over 4 beats, best phase
    -3.768934, // harmonic change over 5 beats, best phase
    -1.683498, // harmonic change over 6 beats, best phase
    -1.336526, // harmonic change over 7 beats, best phase
    0.185442,  // harmonic change over 8 beats, best phase
    1.167679,  // harmonic change, alternate beats' contrast (size)
    -0.343048, // bass onset, alternate beats' contrast (size)
    0.305102,  // onset, alternate beats' contrast (size)
    -0.235891, // harmonic change, halved beats' alternate contrast (size)
    -0.204971, // bass onset, halved beats' alternate contrast (size)
    0.130527,  // onset, halved beats' alternate contrast (size)
    -0.179486, // bar model's best score, kept
    -0.245250, // bar kernel's best phase, kept
    0.117023,  // bar model's best score, halved
    0.052690,  // bar kernel's best phase, halved
    0.085723,  // bar model's best score, doubled
    -0.061353, // bar kernel's best phase, doubled
    -1.407978, // log2(beat s / 0.5)
    1.802547,  // bias
];

/// The learned score of doubling them (their half notes were tracked: a
/// beat falls halfway between each two), against 0 for keeping them.
pub const DOUBLE_WEIGHTS: [f64; LEVEL_FEATURES] = [
    1.017479,  // harmonic change over 2 beats, best phase
    0.483111,  // harmonic change over 3 beats, best phase
    -0.666048, // harmonic change over 4 beats, best phase
    2.977360,  // harmonic change over 5 beats, best phase
    0.320308,  // harmonic change over 6 beats, best phase
    0.211584,  // harmonic change over 7 beats, best phase
    -0.120642, // harmonic change over 8 beats, best phase
    1.233180,  // harmonic change, alternate beats' contrast (size)
    0.110110,  // bass onset, alternate beats' contrast (size)
    0.109288,  // onset, alternate beats' contrast (size)
    -0.234291, // harmonic change, halved beats' alternate contrast (size)
    -0.307998, // bass onset, halved beats' alternate contrast (size)
    0.136888,  // onset, halved beats' alternate contrast (size)
    -0.198678, // bar model's best score, kept
    -0.025868, // bar kernel's best phase, kept
    -0.012946, // bar model's best score, halved
    0.059230,  // bar kernel's best phase, halved
    -0.365137, // bar model's best score, doubled
    0.375341,  // bar kernel's best phase, doubled
    0.576225,  // log2(beat s / 0.5)
    -1.832803, // bias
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
    1.730406,  // share of beats the point after has the stronger bass onset
    7.215436,  // share of beats the point after has the stronger onset
    0.783210,  // bar model's best score, points between less beats
    0.727097,  // bar kernel's best phase, points between less beats
    -2.672126, // bias
];

/// How much the move must score (chosen by the training's
/// cross-validation).
pub const OFFBEAT_MARGIN: f64 = 3.0;

/// Whether the beats were tracked on the off-beats: the move onto the
/// points between them scores above [`OFFBEAT_MARGIN`].
pub fn offbeat(features: &[f64; OFFBEAT_FEATURES]) -> bool {
    dot(features, &OFFBEAT_WEIGHTS) > OFFBEAT_MARGIN
}
