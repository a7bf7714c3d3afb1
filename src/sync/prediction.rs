//! Extrapolating a timestamped state to another time.
//!
//! Every state on the wire carries the time it was computed and its
//! derivative, so either side can predict it at "now" (the paper's answer to
//! network delay). The paper predicts along a straight line; the oscillator's
//! limit cycle is a circle, so predicting along its rotation stays exact for
//! much longer delays.

use super::oscillator::Vec2;

/// How a timestamped state is carried to another time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Prediction {
    /// No prediction: the state is used as it was received.
    None,
    /// The paper's straight line: X + Δt·Ẋ, derivative unchanged.
    #[default]
    Linear,
    /// Along the rotation the derivative describes. The angular rate
    /// a = (x·ẏ − y·ẋ)/r² turns the state and its derivative by a·Δt: on
    /// the limit cycle that is exact for any Δt, where the straight line
    /// leaves the circle and lags. The radius moves with the radial rate
    /// λ = (x·ẋ + y·ẏ)/r² as the oscillator's does: its free flow pulls
    /// every radius towards 1 at a rate that relaxes like e^(−2ωt), so the
    /// radius goes as r·e^(λ·τ) with τ = (1 − e^(−2|a|Δt))/(2|a|) (Δt
    /// itself while it is short), and never past 1 nor back past where it
    /// started. It stays between r and 1 for any Δt, so no delay can blow a
    /// state up. A mean of states on the circle, whose radial rate is 0,
    /// keeps its radius while it turns. Backwards in time (a state from a
    /// clock ahead), only the turn is taken.
    Rotation,
}

impl std::str::FromStr for Prediction {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "none" => Ok(Self::None),
            "linear" => Ok(Self::Linear),
            "rotation" => Ok(Self::Rotation),
            other => Err(format!(
                "unknown prediction `{other}` (expected none, linear or rotation)"
            )),
        }
    }
}

impl std::fmt::Display for Prediction {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::None => "none",
            Self::Linear => "linear",
            Self::Rotation => "rotation",
        })
    }
}

impl Prediction {
    /// The state `pos` with derivative `vel`, carried `dt` seconds forward
    /// (backward if negative). Returns the predicted state and derivative.
    pub fn extrapolate(self, pos: Vec2, vel: Vec2, dt: f64) -> (Vec2, Vec2) {
        match self {
            Self::None => (pos, vel),
            Self::Linear => (pos + vel * dt, vel),
            Self::Rotation => {
                let r2 = pos.norm2();
                if !(r2 >= 1e-12) {
                    // At the centre there is no phase to turn.
                    return (pos, vel);
                }
                let angular = (pos.x * vel.y - pos.y * vel.x) / r2;
                let radial = (pos.x * vel.x + pos.y * vel.y) / r2;
                let angle = angular * dt;
                let r = r2.sqrt();
                let scale = if dt > 0.0 {
                    let k = 2.0 * angular.abs();
                    let tau = if k * dt > 1e-9 { -(-k * dt).exp_m1() / k } else { dt };
                    let moved = r * (radial * tau).exp();
                    moved.clamp(r.min(1.0), r.max(1.0)) / r
                } else {
                    1.0
                };
                (pos.rotated(angle) * scale, vel.rotated(angle) * scale)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sync::oscillator::free_flow;

    #[test]
    fn rotation_is_exact_on_the_limit_cycle() {
        let omega = std::f64::consts::PI;
        let pos = Vec2::from_phase(0.3);
        let vel = free_flow(omega, pos);
        for dt in [0.01, 0.25, 1.0, 2.0] {
            let (p, _) = Prediction::Rotation.extrapolate(pos, vel, dt);
            assert!(p.distance(Vec2::from_phase(0.3 + omega * dt)) < 1e-12);
        }
    }

    /// The free flow's true state after `dt` from `pos` (small steps of
    /// the exact oscillator).
    fn flow(omega: f64, pos: Vec2, dt: f64) -> Vec2 {
        let mut p = pos;
        let h = 1e-4;
        for _ in 0..(dt / h).round() as usize {
            // Midpoint steps: accurate to well under 1e-6 here.
            let mid = p + free_flow(omega, p) * (h / 2.0);
            p = p + free_flow(omega, mid) * h;
        }
        p
    }

    /// Near the cycle and off it, for delays up to 2 s (a whole period):
    /// the rotation stays on the true phase (the Hopf flow turns at ω at
    /// any radius), its radius between the start's and 1, and close to the
    /// true state; the state at r = 0.7 carried 1 s stays in the disk of
    /// radius 1.05 (the old radial straight line reached r = 2.3 there).
    #[test]
    fn rotation_keeps_the_phase_and_bounds_the_radius_near_the_cycle() {
        let omega = std::f64::consts::PI;
        for r0 in [0.3, 0.7, 0.9, 0.98, 1.0, 1.02, 1.1, 1.5] {
            for phi in [0.0, 2.0, -2.5] {
                let pos = Vec2::from_phase(phi) * r0;
                let vel = free_flow(omega, pos);
                for dt in [0.01, 0.1, 0.4, 1.0, 2.0] {
                    let (p, _) = Prediction::Rotation.extrapolate(pos, vel, dt);
                    let truth = flow(omega, pos, dt);
                    let phase_error = crate::sync::wrap_angle(p.phase() - truth.phase()).abs();
                    assert!(phase_error < 1e-6, "r {r0} dt {dt}: phase off by {phase_error}");
                    let r = p.norm();
                    assert!(
                        r >= r0.min(1.0) - 1e-12 && r <= r0.max(1.0) + 1e-12,
                        "r {r0} dt {dt}: radius {r}"
                    );
                    // The radius relaxes like the true one, a little slower.
                    assert!(
                        (r - truth.norm()).abs() <= (r0 - truth.norm()).abs() + 1e-9,
                        "r {r0} dt {dt}: radius {r}, truth {}",
                        truth.norm()
                    );
                }
            }
        }
        let pos = Vec2::from_phase(1.0) * 0.7;
        let (p, _) = Prediction::Rotation.extrapolate(pos, free_flow(omega, pos), 1.0);
        assert!(p.norm() <= 1.05, "r = 0.7 carried 1 s: radius {}", p.norm());
    }

    /// Any state, any delay, forward or back: the prediction stays finite
    /// and within the larger of its radius and 1; a mean of states on the
    /// circle (radial rate 0) keeps its radius.
    #[test]
    fn rotation_never_blows_a_state_up() {
        let mut rng = crate::swarm::Rng::new(7);
        for _ in 0..10_000 {
            let pos = Vec2::new(rng.symmetric(3.0), rng.symmetric(3.0));
            let vel = Vec2::new(rng.symmetric(50.0), rng.symmetric(50.0));
            let dt = rng.symmetric(100.0);
            let (p, v) = Prediction::Rotation.extrapolate(pos, vel, dt);
            assert!(p.x.is_finite() && p.y.is_finite() && v.x.is_finite() && v.y.is_finite());
            assert!(
                p.norm() <= pos.norm().max(1.0) * (1.0 + 1e-12),
                "{pos:?} {vel:?} {dt}: {p:?}"
            );
        }
        let omega = std::f64::consts::PI;
        let mean = Vec2::from_phase(0.4) * 0.6;
        let vel = Vec2::new(-mean.y, mean.x) * omega;
        let (p, _) = Prediction::Rotation.extrapolate(mean, vel, 1.5);
        assert!((p.norm() - 0.6).abs() < 1e-12);
        assert!(crate::sync::wrap_angle(p.phase() - (0.4 + omega * 1.5)).abs() < 1e-12);
    }

    /// The paper's straight line on the cycle: after Δt its error is the
    /// distance from the tangent's point to the arc's,
    /// |(1 − cos ωΔt, ωΔt − sin ωΔt)|, growing without bound.
    #[test]
    fn linear_error_on_the_cycle_is_the_tangent_s() {
        let omega = std::f64::consts::PI;
        let pos = Vec2::from_phase(0.7);
        let vel = free_flow(omega, pos);
        for dt in [0.01, 0.1, 0.4, 1.0, 2.0] {
            let (p, _) = Prediction::Linear.extrapolate(pos, vel, dt);
            let w = omega * dt;
            let theory = ((1.0 - w.cos()).powi(2) + (w - w.sin()).powi(2)).sqrt();
            let error = p.distance(Vec2::from_phase(0.7 + w));
            assert!((error - theory).abs() < 1e-12, "dt {dt}: {error} against {theory}");
        }
    }

    #[test]
    fn linear_lags_and_leaves_the_circle() {
        let omega = std::f64::consts::PI;
        let pos = Vec2::from_phase(0.0);
        let vel = free_flow(omega, pos);
        let (p, v) = Prediction::Linear.extrapolate(pos, vel, 0.25);
        // A quarter of a half period: the chord's end is outside the circle and behind.
        assert!(p.norm() > 1.2);
        assert!(p.phase() < omega * 0.25 - 0.1);
        assert_eq!(v, vel);
        assert_eq!(Prediction::None.extrapolate(pos, vel, 5.0), (pos, vel));
    }
}
