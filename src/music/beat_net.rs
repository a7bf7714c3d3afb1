//! The beat net: how much each moment of a recording sounds like a beat as
//! notated (a quarter of 4/4, not the eighths of its hi-hat), a score (the
//! log-odds of a beat there) from a small learned model (one hidden layer,
//! a logistic output) over the spectral flux of
//! [`spectrum::RISE_GROUPS`] groups of bands around that moment. It does
//! not track beats; the level ([`crate::music::bar_model::level`]) weighs
//! what it says at the tracked beats and between them.
//!
//! Its input, per net frame ([`POOL`] feature frames, 50 a second): each
//! group's flux, the largest over the frame, over its mean over the song
//! (summed over the groups), log-compressed ([`inputs`]); the net reads
//! the frames within [`FINE`] of the moment, and the means of blocks of
//! [`BLOCK`] frames within [`COARSE`] blocks (about 2 s each side).
//! The weights are learned by scripts/beats/train_beat_net.py (on the
//! training songs only; `--write` rewrites `beat_net/weights.rs`).

use crate::music::spectrum::{self, Features};

#[rustfmt::skip]
mod weights;

/// Feature frames per net frame.
pub const POOL: usize = 4;
/// Band groups per net frame.
pub const GROUPS: usize = spectrum::RISE_GROUPS;
/// Net frames read each side of the moment.
pub const FINE: usize = 10;
/// Net frames per block of the coarse view.
pub const BLOCK: usize = 5;
/// Blocks read each side of the moment's block.
pub const COARSE: usize = 20;
/// The net's inputs per moment: the fine view, then the coarse one, each
/// offset (earliest first) a row of [`GROUPS`].
pub const INPUTS: usize = (2 * FINE + 1 + 2 * COARSE + 1) * GROUPS;
/// Units of the hidden layer.
pub const HIDDEN: usize = 32;
/// How much the song's mean flux per frame is scaled by before the log.
const GAIN: f64 = 4.0;
/// The score's bound either way: past it the probability is within 1e-7
/// of 0 or 1, and a sound far from any the net learned from (a clean
/// synthesizer's) must not weigh without bound.
pub const SCORE_LIMIT: f64 = 16.0;

/// The net frames of a song's flux `rises` (feature frames): the largest
/// of each [`POOL`] frames per group, over the mean of their sum over the
/// groups, log-compressed (`ln(1 + GAIN · x / mean)`). Silence is zeros.
pub fn inputs(rises: &[[f64; GROUPS]]) -> Vec<[f64; GROUPS]> {
    let mut pooled: Vec<[f64; GROUPS]> = rises
        .chunks_exact(POOL)
        .map(|chunk| {
            let mut out = [0.0f64; GROUPS];
            for row in chunk {
                for (o, v) in out.iter_mut().zip(row) {
                    *o = (*o).max(*v);
                }
            }
            out
        })
        .collect();
    let mean = pooled.iter().map(|r| r.iter().sum::<f64>()).sum::<f64>() / pooled.len().max(1) as f64;
    if mean > 0.0 {
        for v in pooled.iter_mut().flatten() {
            *v = (GAIN * *v / mean).ln_1p();
        }
    }
    pooled
}

/// The net's score at each net frame of `features`: the log-odds that a
/// beat falls there, within ±[`SCORE_LIMIT`]. (Scores, not probabilities:
/// where the net is sure, probabilities all sit at 1 and their means no
/// longer tell a kick from a hi-hat.)
pub fn scores(features: &Features) -> Vec<f64> {
    scores_of(&inputs(&features.rises))
}

/// The score at each of the net frames `x` ([`inputs`]).
fn scores_of(x: &[[f64; GROUPS]]) -> Vec<f64> {
    let n = x.len();
    // The coarse view's blocks: means over BLOCK frames (the last padded
    // with silence).
    let blocks: Vec<[f64; GROUPS]> = x
        .chunks(BLOCK)
        .map(|chunk| {
            let mut out = [0.0f64; GROUPS];
            for row in chunk {
                for (o, v) in out.iter_mut().zip(row) {
                    *o += v / BLOCK as f64;
                }
            }
            out
        })
        .collect();
    let hidden_weights = &weights::HIDDEN_WEIGHTS;
    (0..n)
        .map(|j| {
            let mut h: [f64; HIDDEN] = std::array::from_fn(|k| f64::from(weights::HIDDEN_BIAS[k]));
            let mut add = |slot: usize, row: &[f64; GROUPS]| {
                for (g, v) in row.iter().enumerate() {
                    if *v == 0.0 {
                        continue;
                    }
                    let w = &hidden_weights[(slot * GROUPS + g) * HIDDEN..][..HIDDEN];
                    for (hk, wk) in h.iter_mut().zip(w) {
                        *hk += v * f64::from(*wk);
                    }
                }
            };
            for i in 0..=2 * FINE {
                if let Some(row) = (j + i).checked_sub(FINE).and_then(|f| x.get(f)) {
                    add(i, row);
                }
            }
            let block = j / BLOCK;
            for i in 0..=2 * COARSE {
                if let Some(row) = (block + i).checked_sub(COARSE).and_then(|b| blocks.get(b)) {
                    add(2 * FINE + 1 + i, row);
                }
            }
            let z = h
                .iter()
                .zip(&weights::OUTPUT_WEIGHTS)
                .map(|(hk, wk)| hk.max(0.0) * f64::from(*wk))
                .sum::<f64>()
                + f64::from(weights::OUTPUT_BIAS);
            z.clamp(-SCORE_LIMIT, SCORE_LIMIT)
        })
        .collect()
}

/// The score at feature frame `frame`: the largest over its net frame
/// (the nearest, a half rounded up) and the two beside it; past the end,
/// the lowest there is.
pub fn at(scores: &[f64], frame: usize) -> f64 {
    let j = (frame + POOL / 2) / POOL;
    let n = scores.len();
    scores[j.saturating_sub(1).min(n)..(j + 2).min(n)]
        .iter()
        .fold(-SCORE_LIMIT, |m, v| m.max(*v))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_weights_fit_the_inputs() {
        assert_eq!(weights::HIDDEN_WEIGHTS.len(), INPUTS * HIDDEN);
        assert_eq!(weights::HIDDEN_BIAS.len(), HIDDEN);
        assert_eq!(weights::OUTPUT_WEIGHTS.len(), HIDDEN);
    }

    #[test]
    fn inputs_pool_the_largest_and_do_not_depend_on_the_gain() {
        let mut rises = vec![[0.0; GROUPS]; 8];
        rises[1][0] = 2.0;
        rises[2][0] = 1.0;
        rises[5][3] = 4.0;
        let x = inputs(&rises);
        assert_eq!(x.len(), 2);
        // Mean of the pooled sums: (2 + 4) / 2 = 3.
        assert!((x[0][0] - (GAIN * 2.0 / 3.0).ln_1p()).abs() < 1e-12);
        assert!((x[1][3] - (GAIN * 4.0 / 3.0).ln_1p()).abs() < 1e-12);
        assert_eq!(x[0][3], 0.0);
        let louder: Vec<[f64; GROUPS]> = rises.iter().map(|r| r.map(|v| 10.0 * v)).collect();
        assert_eq!(inputs(&louder), x);
    }

    #[test]
    fn at_reads_the_nearest_net_frame_and_its_neighbours() {
        let act = [0.1, 0.9, 0.2, 0.3, 0.05, -2.0];
        // Feature frame 8 is net frame 2: the largest of frames 1 to 3.
        assert_eq!(at(&act, 8), 0.9);
        // Frame 14 rounds up to net frame 4: frames 3 to 5.
        assert_eq!(at(&act, 14), 0.3);
        // Past the end: the last frames there are.
        assert_eq!(at(&act, 18), 0.05);
        assert_eq!(at(&act, 22), -2.0);
        assert_eq!(at(&act, 40), -SCORE_LIMIT);
    }

    #[test]
    fn silence_scores_the_same_everywhere_and_within_the_limit() {
        let z = scores_of(&vec![[0.0; GROUPS]; 30]);
        assert_eq!(z.len(), 30);
        assert!(z.iter().all(|&a| (a - z[0]).abs() < 1e-12 && a.abs() <= SCORE_LIMIT));
    }

    #[test]
    fn a_sound_far_from_the_training_scores_within_the_limit() {
        let loud = vec![[1e6; GROUPS]; 30];
        assert!(scores_of(&loud).iter().all(|a| a.abs() <= SCORE_LIMIT));
    }
}
