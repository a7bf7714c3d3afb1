//! How synchronized a group was, from the robots' traces: the phase spread
//! over time on a common time grid, the convergence time, the tempo error.

use crate::robot::trace::TraceRow;
use crate::sync::{phase_spread, wrap_angle, PhaseSpread};

/// A gap between two rows longer than this (seconds) means the robot was not
/// running in between (killed, restarted): no phase is read there.
pub const MAX_ROW_GAP_S: f64 = 0.25;

/// The phase of a trace at time `t`, interpolated along the shorter arc
/// between the rows around it; `None` outside the trace or inside a gap.
pub fn phase_at(rows: &[TraceRow], t: f64) -> Option<f64> {
    let i = rows.partition_point(|r| r.time < t);
    if i < rows.len() && rows[i].time == t {
        return Some(rows[i].phi);
    }
    if i == 0 || i >= rows.len() {
        return None;
    }
    let (a, b) = (&rows[i - 1], &rows[i]);
    let span = b.time - a.time;
    if !(span > 0.0 && span <= MAX_ROW_GAP_S) {
        return None;
    }
    let f = (t - a.time) / span;
    Some(wrap_angle(a.phi + wrap_angle(b.phi - a.phi) * f))
}

/// The group at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Shared-clock time.
    pub t: f64,
    /// How many traces had a phase then.
    pub members: usize,
    /// Their spread.
    pub spread: PhaseSpread,
}

/// The spread every `dt` seconds from `from` to `to`, over the traces that
/// have a phase at each instant; instants with fewer than `min_members` are
/// left out.
pub fn timeline(traces: &[&[TraceRow]], from: f64, to: f64, dt: f64, omega: f64, min_members: usize) -> Vec<Sample> {
    let mut out = Vec::new();
    if !(dt > 0.0) || !(to >= from) {
        return out;
    }
    let steps = ((to - from) / dt).floor() as usize;
    let mut phases = Vec::with_capacity(traces.len());
    for k in 0..=steps {
        let t = from + k as f64 * dt;
        phases.clear();
        phases.extend(traces.iter().filter_map(|r| phase_at(r, t)));
        if phases.len() >= min_members.max(1) {
            out.push(Sample {
                t,
                members: phases.len(),
                spread: phase_spread(&phases, omega),
            });
        }
    }
    out
}

/// The convergence hold by default, s: the widest gap must stay under
/// epsilon this long before the group is said to have converged.
pub const DEFAULT_HOLD_S: f64 = 1.0;

/// When a run settled: the first instant from which every point is good
/// through the last, provided that leaves at least `hold_s` between it and
/// the last point; `None` otherwise (never settled, or settled too late to
/// tell: one good final sample is not convergence). Points are (time,
/// good), in time order. The one rule for `chorus analyze`, the swarm lab
/// and its sweep.
pub fn settled_at(points: impl IntoIterator<Item = (f64, bool)>, hold_s: f64) -> Option<f64> {
    let (mut since, mut last) = (None, None);
    for (t, good) in points {
        if good {
            since.get_or_insert(t);
        } else {
            since = None;
        }
        last = Some(t);
    }
    let (since, last) = (since?, last?);
    (last - since >= hold_s).then_some(since)
}

/// The first instant from which the widest gap stays under `epsilon_ms` to
/// the end of the samples, held at least `hold_s` ([`settled_at`]); `None`
/// if it never settles so.
pub fn convergence_time(samples: &[Sample], epsilon_ms: f64, hold_s: f64) -> Option<f64> {
    settled_at(samples.iter().map(|s| (s.t, s.spread.max_ms < epsilon_ms)), hold_s)
}

/// RMS and largest of the widest gap over the samples, in ms:
/// (mean of `rms_ms`² under the root, max of `max_ms`).
pub fn steady_spread_ms(samples: &[Sample]) -> Option<(f64, f64)> {
    if samples.is_empty() {
        return None;
    }
    let rms = (samples.iter().map(|s| s.spread.rms_ms.powi(2)).sum::<f64>() / samples.len() as f64).sqrt();
    let max = samples.iter().map(|s| s.spread.max_ms).fold(0.0, f64::max);
    Some((rms, max))
}

/// The trace's phase speed between `from` and `to` (least squares on the
/// unwrapped phase), as a percentage off `omega`. `None` with too few rows.
pub fn tempo_error_percent(rows: &[TraceRow], from: f64, to: f64, omega: f64) -> Option<f64> {
    let window: Vec<&TraceRow> = rows.iter().filter(|r| r.time >= from && r.time <= to).collect();
    if window.len() < 10 {
        return None;
    }
    let mut unwrapped = Vec::with_capacity(window.len());
    let mut acc = window[0].phi;
    unwrapped.push(acc);
    for w in window.windows(2) {
        acc += wrap_angle(w[1].phi - w[0].phi);
        unwrapped.push(acc);
    }
    let n = window.len() as f64;
    let t0 = window[0].time;
    let mt = window.iter().map(|r| r.time - t0).sum::<f64>() / n;
    let mp = unwrapped.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (r, p) in window.iter().zip(&unwrapped) {
        let dx = r.time - t0 - mt;
        sxy += dx * (p - mp);
        sxx += dx * dx;
    }
    (sxx > 0.0).then(|| (sxy / sxx / omega - 1.0) * 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn trace(offset: f64, rate: f64, from: f64, to: f64) -> Vec<TraceRow> {
        let mut v = Vec::new();
        let mut t = from;
        while t <= to {
            let phi = wrap_angle(offset + rate * t);
            v.push(TraceRow {
                time: t,
                phi,
                x: phi.cos(),
                y: phi.sin(),
                coupled: true,
                n: 2,
                kappa: 1.0,
            });
            t += 0.01;
        }
        v
    }

    /// One good final sample, or a good stretch shorter than the hold, is
    /// not convergence; a bad sample starts the hold again.
    #[test]
    fn settling_needs_the_hold() {
        let pts = |v: &[(f64, bool)]| v.to_vec();
        assert_eq!(settled_at(pts(&[(0.0, false), (1.0, false), (2.0, true)]), 1.0), None);
        assert_eq!(
            settled_at(pts(&[(0.0, false), (1.0, true), (2.0, true)]), 1.0),
            Some(1.0)
        );
        assert_eq!(
            settled_at(
                pts(&[(0.0, true), (1.0, true), (1.5, false), (2.0, true), (2.5, true)]),
                1.0
            ),
            None
        );
        assert_eq!(settled_at(pts(&[(0.0, true), (3.0, true)]), 1.0), Some(0.0));
        assert_eq!(settled_at(Vec::new(), 0.0), None);
        assert_eq!(settled_at(pts(&[(5.0, true)]), 0.0), Some(5.0));
    }

    #[test]
    fn spread_convergence_and_tempo_from_traces() {
        let omega = PI;
        let a = trace(0.0, omega, 0.0, 10.0);
        // 5 ms behind: 0.005·π rad.
        let b = trace(-0.005 * PI, omega, 0.0, 10.0);
        let s = timeline(&[&a, &b], 1.0, 9.0, 0.1, omega, 2);
        assert_eq!(s.len(), 81);
        assert!(s.iter().all(|x| (x.spread.max_ms - 5.0).abs() < 1e-6));
        assert_eq!(convergence_time(&s, 10.0, 1.0), Some(1.0));
        assert_eq!(convergence_time(&s, 4.0, 1.0), None);
        // Held 8 s, not 9.
        assert_eq!(convergence_time(&s, 10.0, 8.0), Some(1.0));
        assert_eq!(convergence_time(&s, 10.0, 8.01), None);
        let fast = trace(0.0, omega * 1.02, 0.0, 10.0);
        let e = tempo_error_percent(&fast, 1.0, 9.0, omega).expect("enough rows");
        assert!((e - 2.0).abs() < 1e-6, "{e}");
        // A gap in a trace hides it there.
        let mut gappy = a.clone();
        gappy.retain(|r| r.time < 4.0 || r.time > 5.0);
        assert_eq!(phase_at(&gappy, 4.5), None);
        assert!(phase_at(&gappy, 3.5).is_some());
    }
}
