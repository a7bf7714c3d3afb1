//! Corrections a choreographer makes to a beat grid (pure): the meter,
//! where bar 1 starts, a tapped tempo, the tempo halved or doubled, one
//! beat moved. Each gives a new grid; the studio saves it with the dance
//! (`choreo::Music::grid`).

use crate::choreo::BeatGrid;

use super::tempo::Analysis;

/// The grid the analysis found.
pub fn from_analysis(a: &Analysis) -> BeatGrid {
    BeatGrid {
        beats: a.beats.clone(),
        downbeats: a.downbeats.clone(),
    }
}

/// Beats a bar: the most common spacing of the downbeats, in beats (4
/// with fewer than two downbeats).
pub fn meter(g: &BeatGrid) -> usize {
    let mut places = downbeat_indices(g);
    places.sort_unstable();
    let mut counts = [0usize; 13];
    for w in places.windows(2) {
        if let Some(c) = counts.get_mut(w[1] - w[0]) {
            *c += 1;
        }
    }
    (1..13)
        .max_by_key(|&m| (counts[m], m == 4))
        .filter(|&m| counts[m] > 0)
        .unwrap_or(4)
}

fn downbeat_indices(g: &BeatGrid) -> Vec<usize> {
    g.downbeats
        .iter()
        .filter_map(|d| g.beats.iter().position(|b| b == d))
        .collect()
}

/// Bars of `meter` beats, bar 1 on the beat nearest `t` (music time), and
/// every `meter`-th beat either side of it a downbeat.
pub fn bar_starts_at(g: &BeatGrid, t: f64, meter: usize) -> BeatGrid {
    let meter = meter.max(1);
    let Some(anchor) = nearest(&g.beats, t) else {
        return g.clone();
    };
    BeatGrid {
        beats: g.beats.clone(),
        downbeats: g
            .beats
            .iter()
            .enumerate()
            .filter(|(i, _)| (*i as i64 - anchor as i64).rem_euclid(meter as i64) == 0)
            .map(|(_, b)| *b)
            .collect(),
    }
}

/// The same bars, `meter` beats each from the first downbeat (or the first
/// beat).
pub fn with_meter(g: &BeatGrid, meter: usize) -> BeatGrid {
    let first = g.downbeats.first().or(g.beats.first()).copied().unwrap_or(0.0);
    bar_starts_at(g, first, meter)
}

/// A steady grid from taps (music times, at least four): the tempo and
/// the phase of the least-squares line through them, one tap a beat,
/// spread over `[0, duration_s]`; the first tap is bar 1. `None` for fewer
/// than four taps or taps that do not move forward.
pub fn tapped(taps: &[f64], duration_s: f64, meter: usize) -> Option<BeatGrid> {
    if taps.len() < 4 || taps.windows(2).any(|w| !(w[1] > w[0])) || !(duration_s > 0.0) {
        return None;
    }
    // t_k = t0 + k·p by least squares over k = 0..n.
    let n = taps.len() as f64;
    let (mk, mt) = ((n - 1.0) / 2.0, taps.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (k, t) in taps.iter().enumerate() {
        let dk = k as f64 - mk;
        sxy += dk * (t - mt);
        sxx += dk * dk;
    }
    let period = sxy / sxx;
    if !(period > 0.05 && period < 5.0) {
        return None;
    }
    let t0 = mt - period * mk;
    let first = t0 - (t0 / period).floor() * period;
    let count = ((duration_s - first) / period).floor() as usize + 1;
    let beats: Vec<f64> = (0..count).map(|k| first + k as f64 * period).collect();
    let grid = BeatGrid {
        beats,
        downbeats: Vec::new(),
    };
    Some(bar_starts_at(&grid, t0, meter))
}

/// Half the tempo, for a grid whose eighths were taken for the beat: every
/// other beat, from the one nearest `t` (the playhead on a beat heard as
/// one), each kept where it was (a tempo change stays), and the bars
/// re-fitted at `meter` from the kept beat nearest bar 1.
pub fn halved(g: &BeatGrid, t: f64, meter: usize) -> BeatGrid {
    let Some(keep) = nearest(&g.beats, t) else {
        return g.clone();
    };
    let beats: Vec<f64> = g.beats.iter().skip(keep % 2).step_by(2).copied().collect();
    refit(g, beats, meter)
}

/// Double the tempo, for a grid whose half notes were taken for the beat:
/// a beat halfway between each two (a tempo change stays), and the bars
/// re-fitted at `meter` from bar 1.
pub fn doubled(g: &BeatGrid, meter: usize) -> BeatGrid {
    let mut beats = Vec::with_capacity(g.beats.len() * 2);
    for w in g.beats.windows(2) {
        beats.extend([w[0], (w[0] + w[1]) / 2.0]);
    }
    beats.extend(g.beats.last());
    refit(g, beats, meter)
}

/// `beats` in place of `g`'s, in bars of `meter` from the beat nearest
/// `g`'s bar 1 (its first downbeat, or its first beat).
fn refit(g: &BeatGrid, beats: Vec<f64>, meter: usize) -> BeatGrid {
    let first = g.downbeats.first().or(g.beats.first()).copied().unwrap_or(0.0);
    let grid = BeatGrid {
        beats,
        downbeats: Vec::new(),
    };
    bar_starts_at(&grid, first, meter)
}

/// The median spacing of the beats, s (`None` for fewer than two).
pub fn beat_s(g: &BeatGrid) -> Option<f64> {
    super::tempo::median_gap(&g.beats)
}

/// Beat `index` moved to `t`, kept between its neighbours; a downbeat on
/// it moves with it.
pub fn moved(g: &BeatGrid, index: usize, t: f64) -> BeatGrid {
    let Some(&old) = g.beats.get(index) else {
        return g.clone();
    };
    let lo = index.checked_sub(1).map_or(f64::NEG_INFINITY, |i| g.beats[i] + 0.01);
    let hi = g.beats.get(index + 1).map_or(f64::INFINITY, |b| b - 0.01);
    if !(lo < hi) || !t.is_finite() {
        return g.clone();
    }
    let new = t.clamp(lo, hi).max(0.0);
    let mut out = g.clone();
    out.beats[index] = new;
    for d in out.downbeats.iter_mut() {
        if *d == old {
            *d = new;
        }
    }
    out
}

/// The index of the beat nearest `t`.
pub fn nearest(beats: &[f64], t: f64) -> Option<usize> {
    (0..beats.len()).min_by(|a, b| (beats[*a] - t).abs().total_cmp(&(beats[*b] - t).abs()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize, meter: usize) -> BeatGrid {
        let beats: Vec<f64> = (0..n).map(|k| 0.5 * k as f64).collect();
        BeatGrid {
            downbeats: beats.iter().copied().step_by(meter).collect(),
            beats,
        }
    }

    #[test]
    fn the_meter_and_bar_one_can_be_set() {
        let g = grid(16, 4);
        assert_eq!(meter(&g), 4);
        let three = with_meter(&g, 3);
        assert_eq!(meter(&three), 3);
        assert_eq!(three.downbeats[..3], [0.0, 1.5, 3.0]);
        // Bar 1 a beat later (a pick-up): every fourth beat from 0.5 s, and
        // the beat before it no downbeat.
        let shifted = bar_starts_at(&g, 0.6, 4);
        assert_eq!(shifted.downbeats[..3], [0.5, 2.5, 4.5]);
        assert_eq!(meter(&shifted), 4);
    }

    #[test]
    fn taps_give_a_steady_grid_through_them() {
        // Taps at 100 BPM from 1.2 s, each off by a few ms.
        let taps = [1.203, 1.797, 2.401, 3.0, 3.598];
        let g = tapped(&taps, 10.0, 4).expect("a grid");
        let p = g.beats[1] - g.beats[0];
        assert!((p - 0.6).abs() < 0.003, "period {p}");
        // The grid goes back to the start and on to the end, through the taps.
        assert!(g.beats[0] < 0.6 && *g.beats.last().expect("beats") > 9.4);
        let near = g.beats[nearest(&g.beats, 1.2).expect("beat")];
        assert!((near - 1.2).abs() < 0.005, "{near}");
        assert!(
            g.downbeats.iter().any(|d| (d - near).abs() < 1e-12),
            "the first tap is bar 1"
        );
        assert!(tapped(&taps[..3], 10.0, 4).is_none());
        assert!(tapped(&[1.0, 1.0, 2.0, 3.0], 10.0, 4).is_none());
    }

    /// Eighths taken for the beat (a ballad at 66 BPM read at 132, bars of
    /// four eighths from 0.3 s) and slowing down: halved from the
    /// playhead's beat, the quarters stay where they were, the tempo change
    /// with them, and the bars of 4 start on the old bar 1.
    #[test]
    fn the_tempo_halved_keeps_every_other_beat_where_it_was() {
        let mut beats = vec![0.3];
        for k in 0..40 {
            let last = beats[beats.len() - 1];
            beats.push(last + 60.0 / 132.0 * (1.0 + 0.005 * f64::from(k)));
        }
        let g = BeatGrid {
            downbeats: beats.iter().copied().step_by(4).collect(),
            beats: beats.clone(),
        };
        // The playhead on beat 5 (odd): the odd beats are kept.
        let h = halved(&g, beats[5] + 0.01, 4);
        assert_eq!(h.beats, beats.iter().copied().skip(1).step_by(2).collect::<Vec<_>>());
        // The playhead on beat 6: the even ones, bar 1 (0.3 s) among them.
        let h = halved(&g, beats[6] - 0.01, 4);
        assert_eq!(h.beats, beats.iter().copied().step_by(2).collect::<Vec<_>>());
        assert_eq!(h.downbeats[..3], [beats[0], beats[8], beats[16]]);
        assert_eq!(meter(&h), 4);
        let (first, last) = (h.beats[1] - h.beats[0], h.beats[20] - h.beats[19]);
        assert!(last > first * 1.15, "the slowing down stays: {first} then {last}");
        assert!((beat_s(&h).expect("beats") / beat_s(&g).expect("beats") - 2.0).abs() < 0.01);
        let empty = BeatGrid {
            beats: Vec::new(),
            downbeats: Vec::new(),
        };
        assert_eq!(halved(&empty, 1.0, 4), empty);
    }

    /// Half notes taken for the beat: doubled, a beat halfway between each
    /// two, and bars of 4 of the new beats from bar 1.
    #[test]
    fn the_tempo_doubled_adds_a_beat_between_each_two() {
        let g = grid(9, 2);
        let d = doubled(&g, 4);
        assert_eq!(d.beats.len(), 17);
        assert_eq!(d.beats[..4], [0.0, 0.25, 0.5, 0.75]);
        assert_eq!(d.downbeats, [0.0, 1.0, 2.0, 3.0, 4.0]);
        assert_eq!(beat_s(&d), Some(0.25));
        // And halved again from bar 1: the grid as it was, in bars of 2.
        assert_eq!(halved(&d, 0.0, 2), g);
    }

    #[test]
    fn a_moved_beat_stays_between_its_neighbours_and_takes_its_downbeat() {
        let g = grid(8, 4);
        let m = moved(&g, 4, 2.1);
        assert_eq!(m.beats[4], 2.1);
        assert!(m.downbeats.contains(&2.1) && !m.downbeats.contains(&2.0));
        let clamped = moved(&g, 4, 9.0);
        assert!((clamped.beats[4] - 2.49).abs() < 1e-12);
        assert_eq!(moved(&g, 99, 1.0), g);
    }
}
