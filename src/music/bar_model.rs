//! The bar model: the beats' level (the tracked beats kept, halved or
//! doubled: a score per change, [`level`]), where a song's bars start (a
//! cue per beat, and for a bar of four a kernel over the bar) and how many
//! of those beats, 2 to 6, they hold (a score per length), all linear over
//! features of the song's beats, the weights learned by
//! scripts/beats/train_bars.py (`--write` rewrites [`HALVE_WEIGHTS`],
//! [`DOUBLE_WEIGHTS`], [`LEVEL_MARGIN`], [`PHASE_WEIGHTS`],
//! [`KERNEL_WEIGHTS`], [`WEIGHTS`] and the lines below).
//!
//! TRAINED: 516 training songs (116 styles of dev, dev2 and the library grooves, 135 left out: no bar length reaches F 0.8),
//! TRAINED: labels 2 beats: 38, 3 beats: 65, 4 beats: 410, 6 beats: 3;
//! TRAINED: bar length right on 0.907 after fitting, 0.886 with 4 folds of styles left out;
//! TRAINED: phase cue: the bar's first beat leads 0.677 of bars with styles left out (the hand-set cue 0.618);
//! TRAINED: bar kernel: the phase of a bar of 4 right on 0.954 of 410 songs with styles left out (the per-beat cue 0.773);
//! TRAINED: level: 586 songs (keep 445, halve 84, double 57), right on 485 with 4 folds of styles left out (kept as tracked: 445), margin 0.0.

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
    0.547065,  // harmonic change contrast
    1.093304,  // bass onset contrast
    0.435393,  // onset contrast
    0.445936,  // half-bar share
    -0.644794, // log2(bar s / 2)
    -0.255044, // log2(bar s / 2)^2
    -0.240116, // bar of 2
    0.283433,  // bar of 3
    1.503928,  // bar of 4
    -0.523910, // bar of 5
    -1.023336, // bar of 6
    0.207188,  // log2(beat s / 0.5) at a bar of 2
    0.165379,  // onset between beats (log ratio) at a bar of 2
    0.471333,  // bars led by their harmonic change
    0.492998,  // bars led by their bass onset
    0.632954,  // harmonic change over half a bar, contrast
    1.010997,  // harmonic change over half a bar, best phase's contrast
    -0.178953, // bar of 2: alternate bars' harmonic change
    0.074291,  // bar of 2: alternate bars' bass onset
    0.108848,  // bar of 2: alternate bars' onset
    0.176343,  // bar of 2: alternate bars' phase cue
    0.327097,  // bar of 2: alternate bars' harmonic change over two beats
    -0.019710, // bar of 3: alternate bars' harmonic change
    0.391254,  // bar of 3: alternate bars' bass onset
    -0.132630, // bar of 3: alternate bars' onset
    -0.147495, // bar of 3: alternate bars' phase cue
    -0.027443, // bar of 3: alternate bars' harmonic change over two beats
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
    -0.210021, // harmonic change, beat before
    -0.236959, // bass onset, beat before
    0.158725,  // onset, beat before
    0.326690,  // harmonic change
    0.407943,  // bass onset
    0.163011,  // onset
    -0.178322, // harmonic change, beat after
    -0.338590, // bass onset, beat after
    -0.065472, // onset, beat after
    0.452780,  // harmonic change over two beats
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
    4.985076,  // beat -2: harmonic change
    0.531668,  // beat -2: bass onset
    -0.385092, // beat -2: onset
    -4.693328, // beat -2: harmonic change over two beats
    2.836640,  // beat -2: harmonic change over a bar
    6.724962,  // beat -1: harmonic change
    -0.173517, // beat -1: bass onset
    -4.476128, // beat -1: onset
    11.639557, // beat -1: harmonic change over two beats
    12.885879, // beat -1: harmonic change over a bar
    5.282036,  // beat: harmonic change
    -2.672348, // beat: bass onset
    -5.254807, // beat: onset
    7.100488,  // beat: harmonic change over two beats
    8.825741,  // beat: harmonic change over a bar
    3.391946,  // beat +1: harmonic change
    -4.294803, // beat +1: bass onset
    -5.475236, // beat +1: onset
    6.518868,  // beat +1: harmonic change over two beats
    9.064106,  // beat +1: harmonic change over a bar
    -1.136818, // beat +2: harmonic change
    -3.346381, // beat +2: bass onset
    -6.097371, // beat +2: onset
    8.733012,  // beat +2: harmonic change over two beats
    6.058032,  // beat +2: harmonic change over a bar
    -3.395623, // beat +3: harmonic change
    -3.547552, // beat +3: bass onset
    -1.055127, // beat +3: onset
    -5.795370, // beat +3: harmonic change over two beats
    -4.078524, // beat +3: harmonic change over a bar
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

/// Features of the beats' level, weighed once per song before the bars
/// (see `tempo::level_features`).
pub const LEVEL_FEATURES: usize = 12;

/// What each level feature is: the harmony's periodicity (the harmonic
/// change over each span of beats at the span's best phase), how every
/// other tracked beat differs from the beats between in each cue, the
/// tempo.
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
    "log2(beat s / 0.5)",
    "bias",
];

/// The learned score of halving the tracked beats (their eighths were
/// tracked: every other one is the beat), against 0 for keeping them, in
/// the order of [`LEVEL_FEATURE_NAMES`].
pub const HALVE_WEIGHTS: [f64; LEVEL_FEATURES] = [
    -0.203527, // harmonic change over 2 beats, best phase
    -2.469511, // harmonic change over 3 beats, best phase
    -1.578211, // harmonic change over 4 beats, best phase
    -3.290160, // harmonic change over 5 beats, best phase
    -1.983326, // harmonic change over 6 beats, best phase
    -1.589899, // harmonic change over 7 beats, best phase
    0.294447,  // harmonic change over 8 beats, best phase
    1.163069,  // harmonic change, alternate beats' contrast (size)
    -0.779588, // bass onset, alternate beats' contrast (size)
    0.253304,  // onset, alternate beats' contrast (size)
    -2.164697, // log2(beat s / 0.5)
    0.778268,  // bias
];

/// The learned score of doubling them (their half notes were tracked: a
/// beat falls halfway between each two), against 0 for keeping them.
pub const DOUBLE_WEIGHTS: [f64; LEVEL_FEATURES] = [
    1.807264,  // harmonic change over 2 beats, best phase
    0.461443,  // harmonic change over 3 beats, best phase
    -0.983190, // harmonic change over 4 beats, best phase
    2.505536,  // harmonic change over 5 beats, best phase
    -0.431147, // harmonic change over 6 beats, best phase
    1.307342,  // harmonic change over 7 beats, best phase
    0.002383,  // harmonic change over 8 beats, best phase
    1.374052,  // harmonic change, alternate beats' contrast (size)
    -0.235486, // bass onset, alternate beats' contrast (size)
    0.184099,  // onset, alternate beats' contrast (size)
    1.225432,  // log2(beat s / 0.5)
    -3.349865, // bias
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
    let dot = |w: &[f64; LEVEL_FEATURES]| features.iter().zip(w).map(|(f, w)| f * w).sum::<f64>();
    let (halve, double) = (dot(&HALVE_WEIGHTS), dot(&DOUBLE_WEIGHTS));
    if halve.max(double) <= LEVEL_MARGIN {
        Level::Keep
    } else if halve >= double {
        Level::Halve
    } else {
        Level::Double
    }
}
