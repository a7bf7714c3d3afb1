//! The Andronov–Hopf oscillator of the paper and its integrators.
//!
//! Free flow with speed ω (period T = 2π/ω):
//!
//! ```text
//! ẋ = −ω [ (x² + y² − 1) x + y ]
//! ẏ = −ω [ (x² + y² − 1) y − x ]
//! ```
//!
//! Its limit cycle is the unit circle, run counter-clockwise: x = cos(ωt + θ),
//! y = sin(ωt + θ), so the phase φ = atan2(y, x) grows at rate ω. (The paper
//! writes x = sin, y = cos, which with its own equations runs backwards.)
//!
//! A follower adds the quorum coupling N·ω·κ·(m − X) towards the group mean m;
//! the leader (the music) follows the free flow only.

use std::f64::consts::TAU;

/// A point of the oscillator's plane, (x, y).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vec2 {
    /// First coordinate.
    pub x: f64,
    /// Second coordinate.
    pub y: f64,
}

impl Vec2 {
    /// A point from its coordinates.
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }

    /// The point on the unit circle at phase `phi` (radians).
    pub fn from_phase(phi: f64) -> Self {
        Self::new(phi.cos(), phi.sin())
    }

    /// Euclidean norm. Without `hypot`'s guard against overflow (it is
    /// several times slower, and the loop and the server take it for every
    /// state): past about 1e154 the norm is +inf, which every check that
    /// uses it reads as too far.
    pub fn norm(self) -> f64 {
        self.norm2().sqrt()
    }

    /// Squared norm.
    pub fn norm2(self) -> f64 {
        self.x * self.x + self.y * self.y
    }

    /// The phase φ = atan2(y, x) in (−π, π].
    pub fn phase(self) -> f64 {
        self.y.atan2(self.x)
    }

    /// Both coordinates finite.
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }

    /// The distance to another point.
    pub fn distance(self, other: Vec2) -> f64 {
        (self - other).norm()
    }

    /// Rotated counter-clockwise by `angle` radians.
    pub fn rotated(self, angle: f64) -> Self {
        let (s, c) = angle.sin_cos();
        Self::new(c * self.x - s * self.y, s * self.x + c * self.y)
    }
}

impl std::ops::Add for Vec2 {
    type Output = Vec2;
    fn add(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x + o.x, self.y + o.y)
    }
}

impl std::ops::Sub for Vec2 {
    type Output = Vec2;
    fn sub(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x - o.x, self.y - o.y)
    }
}

impl std::ops::Mul<f64> for Vec2 {
    type Output = Vec2;
    fn mul(self, k: f64) -> Vec2 {
        Vec2::new(self.x * k, self.y * k)
    }
}

/// How an oscillator step is integrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    /// The paper's explicit Euler step on the whole right-hand side. It
    /// diverges once the coupling gain N·ω·κ times the step exceeds 2, so a
    /// large swarm needs a small step; kept for comparison.
    Euler,
    /// Operator splitting, each part solved exactly: the linear coupling
    /// relaxes towards the mean, X ← m + (X − m)·e^{−N·ω·κ·dt}, then the free
    /// flow runs for dt in closed form (rotation by ω·dt, radius by the exact
    /// solution of ṙ = −ω(r² − 1)r). Stable for any gain and any step.
    #[default]
    Stable,
}

impl std::str::FromStr for Integrator {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "euler" => Ok(Self::Euler),
            "stable" => Ok(Self::Stable),
            other => Err(format!("unknown integrator `{other}` (expected euler or stable)")),
        }
    }
}

/// A virtual oscillator with speed ω and its state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Oscillator {
    /// Angular speed ω in rad/s (period T = 2π/ω).
    pub omega: f64,
    /// The state X = (x, y).
    pub state: Vec2,
}

impl Oscillator {
    /// An oscillator with period `period_s` seconds, on its limit cycle at
    /// phase `phi`.
    pub fn with_period(period_s: f64, phi: f64) -> Self {
        Self {
            omega: TAU / period_s,
            state: Vec2::from_phase(phi),
        }
    }

    /// The period 2π/ω in seconds.
    pub fn period_s(&self) -> f64 {
        TAU / self.omega
    }

    /// The phase φ = atan2(y, x) in (−π, π].
    pub fn phase(&self) -> f64 {
        self.state.phase()
    }

    /// The free flow f_ω at the current state: the derivative to send with
    /// the state. (Never the coupled derivative: that would feed the
    /// extrapolation back into the coupling and detune the group.)
    pub fn free_derivative(&self) -> Vec2 {
        free_flow(self.omega, self.state)
    }

    /// One step of `dt` seconds as a follower coupled with gain
    /// `gain` = N·ω·κ towards `mean`, the group mean extrapolated to the time
    /// of the current state (not to the end of the step: that makes the group
    /// run fast by a margin that grows with N). With `mean` `None` or a gain of
    /// zero it is the free flow. Non-finite inputs are ignored rather than
    /// propagated; a non-positive or non-finite `dt` leaves the state alone.
    pub fn step(&mut self, integrator: Integrator, dt: f64, coupling: Option<(Vec2, f64)>) {
        if !(dt.is_finite() && dt > 0.0) {
            return;
        }
        let coupling = coupling.filter(|(m, gain)| m.is_finite() && gain.is_finite() && *gain > 0.0);
        self.state = match integrator {
            Integrator::Euler => {
                let mut d = free_flow(self.omega, self.state);
                if let Some((m, gain)) = coupling {
                    d = d + (m - self.state) * gain;
                }
                self.state + d * dt
            }
            Integrator::Stable => {
                let relaxed = match coupling {
                    Some((m, gain)) => m + (self.state - m) * (-gain * dt).exp(),
                    None => self.state,
                };
                free_flow_exact(self.omega, relaxed, dt)
            }
        };
    }

    /// One step as the leader: the free flow only, never pulled.
    pub fn step_leader(&mut self, integrator: Integrator, dt: f64) {
        self.step(integrator, dt, None);
    }

    /// Whether the state is usable: finite and not absurdly far from the
    /// limit cycle (an explicit step that blew up). A state that is not must
    /// be re-initialized before it reaches a joint command.
    pub fn is_healthy(&self) -> bool {
        self.state.is_finite() && self.state.norm2() < 1e6 && self.omega.is_finite()
    }
}

/// The free flow f_ω(X) of the Andronov–Hopf oscillator.
pub fn free_flow(omega: f64, s: Vec2) -> Vec2 {
    let e = s.norm2() - 1.0;
    Vec2::new(-omega * (e * s.x + s.y), -omega * (e * s.y - s.x))
}

/// The free flow solved exactly for `dt` seconds from `s`.
///
/// In polar form the flow is θ̇ = ω and, for u = r², u̇ = −2ω(u − 1)u, whose
/// solution is u(t) = u₀ / (u₀ + (1 − u₀)·e^{−2ωt}). The origin is an
/// (unstable) equilibrium and stays put.
pub fn free_flow_exact(omega: f64, s: Vec2, dt: f64) -> Vec2 {
    let u0 = s.norm2();
    if u0 == 0.0 || !u0.is_finite() {
        return s;
    }
    let u = u0 / (u0 + (1.0 - u0) * (-2.0 * omega * dt).exp());
    let scale = (u / u0).sqrt();
    s.rotated(omega * dt) * scale
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn limit_cycle_runs_counter_clockwise_at_omega() {
        let mut o = Oscillator::with_period(2.0, 0.0);
        let dt = 0.001;
        for _ in 0..500 {
            o.step(Integrator::Euler, dt, None);
        }
        // A quarter period later the phase is π/2.
        assert!((o.phase() - PI / 2.0).abs() < 2e-3, "phase {}", o.phase());
    }

    #[test]
    fn exact_flow_matches_fine_euler_off_the_cycle() {
        let omega = 1.3;
        let start = Vec2::new(0.2, -0.1);
        let exact = free_flow_exact(omega, start, 1.5);
        let mut o = Oscillator { omega, state: start };
        for _ in 0..150_000 {
            o.step(Integrator::Euler, 1e-5, None);
        }
        assert!(exact.distance(o.state) < 1e-4, "{exact:?} vs {:?}", o.state);
    }

    #[test]
    fn free_derivative_has_angular_rate_omega_everywhere() {
        let omega = 2.5;
        for s in [Vec2::new(0.3, 0.1), Vec2::new(-2.0, 1.0), Vec2::new(0.0, 0.9)] {
            let d = free_flow(omega, s);
            let rate = (s.x * d.y - s.y * d.x) / s.norm2();
            assert!((rate - omega).abs() < 1e-12);
        }
    }

    #[test]
    fn stable_step_relaxes_onto_the_mean_with_huge_gain() {
        let mut o = Oscillator::with_period(2.0, 0.0);
        let m = Vec2::from_phase(1.0);
        o.step(Integrator::Stable, 0.02, Some((m, 1e6)));
        // Fully relaxed onto m, then advanced by ω·dt along the cycle.
        let expected = m.rotated(PI * 0.02);
        assert!(o.state.distance(expected) < 1e-9);
    }

    #[test]
    fn non_finite_inputs_are_ignored() {
        let mut o = Oscillator::with_period(2.0, 0.5);
        let before = o;
        o.step(Integrator::Stable, f64::NAN, None);
        o.step(Integrator::Euler, f64::INFINITY, None);
        o.step(Integrator::Euler, -1.0, None);
        assert_eq!(o, before);
        o.step(Integrator::Stable, 0.01, Some((Vec2::new(f64::NAN, 0.0), 10.0)));
        o.step(Integrator::Euler, 0.01, Some((Vec2::new(0.0, 0.0), f64::INFINITY)));
        assert!(o.is_healthy());
    }
}
