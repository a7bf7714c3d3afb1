//! How synchronized a group is: phase spread and order parameter.

use std::f64::consts::{PI, TAU};

/// An angle wrapped into (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w == -PI {
        PI
    } else {
        w
    }
}

/// The spread of a group's phases around their circular mean.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseSpread {
    /// The circular mean phase, atan2(Σ sin φ, Σ cos φ).
    pub mean_phase: f64,
    /// Root mean square of each phase's deviation from the circular mean, rad.
    pub rms_rad: f64,
    /// Largest minus smallest deviation: the widest pairwise gap within the
    /// group, rad.
    pub max_rad: f64,
    /// `rms_rad` as time at speed ω, milliseconds.
    pub rms_ms: f64,
    /// `max_rad` as time at speed ω, milliseconds.
    pub max_ms: f64,
    /// Kuramoto's order parameter r = |mean(e^{iφ})| ∈ [0, 1]; 1 is perfect
    /// synchrony.
    pub order: f64,
}

/// The spread of `phases` (radians) for oscillators of speed `omega` (rad/s).
/// An empty group has zero spread and r = 0.
pub fn phase_spread(phases: &[f64], omega: f64) -> PhaseSpread {
    let n = phases.len();
    if n == 0 {
        return PhaseSpread {
            mean_phase: 0.0,
            rms_rad: 0.0,
            max_rad: 0.0,
            rms_ms: 0.0,
            max_ms: 0.0,
            order: 0.0,
        };
    }
    let (s, c) = phases.iter().fold((0.0, 0.0), |(s, c), p| (s + p.sin(), c + p.cos()));
    let mean_phase = s.atan2(c);
    let order = s.hypot(c) / n as f64;
    let mut sum2 = 0.0;
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for p in phases {
        let d = wrap_angle(p - mean_phase);
        sum2 += d * d;
        lo = lo.min(d);
        hi = hi.max(d);
    }
    let rms_rad = (sum2 / n as f64).sqrt();
    let max_rad = hi - lo;
    let to_ms = 1000.0 / omega;
    PhaseSpread {
        mean_phase,
        rms_rad,
        max_rad,
        rms_ms: rms_rad * to_ms,
        max_ms: max_rad * to_ms,
        order,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-12);
        assert!((wrap_angle(TAU + 0.25) - 0.25).abs() < 1e-12);
    }

    #[test]
    fn spread_across_the_wrap_point() {
        // Phases straddling ±π: 20 ms apart at T = 2 s (ω = π → 1 ms = π/1000 rad).
        let omega = PI;
        let d = 0.010 * omega;
        let s = phase_spread(&[PI - d, -PI + d], omega);
        assert!((s.max_ms - 20.0).abs() < 1e-9, "{s:?}");
        assert!((s.rms_ms - 10.0).abs() < 1e-9);
        assert!(s.order > 0.99);
        let opposite = phase_spread(&[0.0, PI], omega);
        assert!(opposite.order < 1e-12);
    }
}
