//! What a state or a mean can honestly be (pure): the server refuses a
//! state that no oscillator of the quorum could have sent, and a robot
//! ignores a mean that no quorum could have broadcast.
//!
//! **The disk.** Inside the unit circle the free flow pushes a state out
//! (ṙ = ω·r·(1 − r²) ≥ 0), outside it pulls it in, and the coupling
//! N·ω·κ·(m − X) pulls it toward the mean, which lies inside the disk that
//! holds every member. A group whose members start on the circle (every
//! agent starts and resets there) therefore never leaves the unit disk;
//! [`MAX_RADIUS`] leaves a quarter for extrapolation and rounding. There is
//! no lower bound: a robot pulled toward the mean of two groups half a cycle
//! apart passes near the centre, honestly.
//!
//! **The derivative.** An agent sends the free flow at its point, ẋ = f_ω(X)
//! (not the coupled derivative), so (ẋ, ẏ) is ω·g(X) with g the flow at
//! ω = 1: parallel to g, turning forward, at an ω no faster than the
//! shortest period allows (a paused leader sends ω = 0). Numbers cross the
//! wire exactly, so an honest state meets this to rounding; the tolerance is
//! a millionth of the flow's size.
//!
//! **The mean.** The mean's point lies in the disk too, and its derivative
//! is a mean of free flows, each at most ω·|g| over the disk: a robot
//! accepts at most twice that at its own ω.

use std::f64::consts::TAU;

use super::oscillator::free_flow;
use super::Vec2;

/// The radius no honest state or mean goes past.
pub const MAX_RADIUS: f64 = 1.25;

/// The fastest ω a participant may run at: the shortest period the
/// configuration allows ([`crate::bounds::PERIOD_S`]).
pub const MAX_OMEGA: f64 = TAU / *crate::bounds::PERIOD_S.start();

/// A derivative may stray from the free flow by this share of the flow.
const FLOW_TOLERANCE: f64 = 1e-6;

/// Why a state or a mean cannot be believed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Implausible {
    /// Its point lies outside [`MAX_RADIUS`].
    #[error("its point is {radius:.4e} from the centre, past the {MAX_RADIUS} no oscillator reaches")]
    OutsideDisk {
        /// |X|.
        radius: f64,
    },
    /// Its derivative is not the free flow at its point.
    #[error("its derivative is not the free flow at its point (off by {off:.3e})")]
    NotFreeFlow {
        /// |Ẋ − ω̂·g(X)| over |Ẋ|.
        off: f64,
    },
    /// Its derivative turns backwards or faster than any period allows.
    #[error("its derivative turns at {omega:.4e} rad/s, outside 0 … {MAX_OMEGA:.1}")]
    Speed {
        /// The ω it says.
        omega: f64,
    },
    /// A mean whose derivative no quorum of oscillators at ω can have.
    #[error("its derivative is {speed:.4e}, past the {bound:.3} a quorum at this ω reaches")]
    MeanTooFast {
        /// |ṁ|.
        speed: f64,
        /// The bound.
        bound: f64,
    },
    /// A number that is not finite.
    #[error("a number is not finite")]
    NotFinite,
}

/// The largest free flow at ω = 1 over the disk of [`MAX_RADIUS`]:
/// |g(X)| = r·√(1 + (r² − 1)²), which grows with r.
fn max_flow() -> f64 {
    let r = MAX_RADIUS;
    r * (1.0 + (r * r - 1.0).powi(2)).sqrt()
}

fn in_disk(pos: Vec2) -> Result<(), Implausible> {
    if !(pos.is_finite()) {
        return Err(Implausible::NotFinite);
    }
    if !(pos.norm() <= MAX_RADIUS) {
        // Told as it is, however large.
        let radius = pos.x.hypot(pos.y);
        return Err(Implausible::OutsideDisk { radius });
    }
    Ok(())
}

/// Whether a state (point and derivative, as sent) is one an oscillator of
/// the quorum could have sent.
pub fn check_state(pos: Vec2, vel: Vec2) -> Result<(), Implausible> {
    in_disk(pos)?;
    if !vel.is_finite() {
        return Err(Implausible::NotFinite);
    }
    let g = free_flow(1.0, pos);
    let g2 = g.norm2();
    let speed = vel.norm();
    if g2 < 1e-24 {
        // At the centre the flow is still: so must the derivative be.
        return if speed <= FLOW_TOLERANCE {
            Ok(())
        } else {
            Err(Implausible::NotFreeFlow { off: speed })
        };
    }
    let omega = (vel.x * g.x + vel.y * g.y) / g2;
    let off = (vel - g * omega).norm();
    if !(off <= FLOW_TOLERANCE * speed.max(g2.sqrt())) {
        return Err(Implausible::NotFreeFlow {
            off: off / speed.max(g2.sqrt()),
        });
    }
    if !(-FLOW_TOLERANCE..=MAX_OMEGA * (1.0 + FLOW_TOLERANCE)).contains(&omega) {
        return Err(Implausible::Speed { omega });
    }
    Ok(())
}

/// Whether a broadcast mean is one a quorum of oscillators at about `omega`
/// could have made.
pub fn check_mean(pos: Vec2, vel: Vec2, omega: f64) -> Result<(), Implausible> {
    in_disk(pos)?;
    if !vel.is_finite() {
        return Err(Implausible::NotFinite);
    }
    let bound = 2.0 * omega.abs() * max_flow();
    let speed = vel.norm();
    if !(speed <= bound) {
        return Err(Implausible::MeanTooFast { speed, bound });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sync::Oscillator;

    #[test]
    fn honest_states_pass_anywhere_in_the_disk() {
        for period in [0.05, 2.0, 3600.0] {
            for r in [0.0, 0.01, 0.5, 1.0, 1.2] {
                for k in 0..12 {
                    let phase = f64::from(k) * 0.5;
                    let mut osc = Oscillator::with_period(period, phase);
                    osc.state = osc.state * r;
                    let v = osc.free_derivative();
                    assert_eq!(check_state(osc.state, v), Ok(()), "T {period} r {r} φ {phase}");
                }
            }
        }
        // A paused leader: on the circle, standing still.
        assert_eq!(check_state(Vec2::new(0.6, 0.8), Vec2::default()), Ok(()));
    }

    #[test]
    fn the_lies_are_named() {
        assert!(matches!(
            check_state(Vec2::new(1e300, 0.0), Vec2::default()),
            Err(Implausible::OutsideDisk { .. })
        ));
        let osc = Oscillator::with_period(2.0, 1.0);
        let v = osc.free_derivative();
        // Turned a little off the flow, or backwards, or too fast.
        let turned = Vec2::new(v.x + 0.01, v.y);
        assert!(matches!(
            check_state(osc.state, turned),
            Err(Implausible::NotFreeFlow { .. })
        ));
        assert!(matches!(
            check_state(osc.state, v * -1.0),
            Err(Implausible::Speed { .. })
        ));
        assert!(matches!(
            check_state(osc.state, v * 100.0),
            Err(Implausible::Speed { .. })
        ));
        assert!(matches!(
            check_state(Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0)),
            Err(Implausible::NotFreeFlow { .. })
        ));
        assert_eq!(check_state(Vec2::new(f64::NAN, 0.0), v), Err(Implausible::NotFinite));
    }

    #[test]
    fn a_mean_is_held_to_the_disk_and_to_the_flows_it_averages() {
        let omega = std::f64::consts::PI;
        let a = Oscillator::with_period(2.0, 0.0);
        let b = Oscillator::with_period(2.0, 0.5);
        let m = (a.state + b.state) * 0.5;
        let dm = (a.free_derivative() + b.free_derivative()) * 0.5;
        assert_eq!(check_mean(m, dm, omega), Ok(()));
        assert!(matches!(
            check_mean(Vec2::new(0.0, 1.3), dm, omega),
            Err(Implausible::OutsideDisk { .. })
        ));
        assert!(matches!(
            check_mean(m, dm * 10.0, omega),
            Err(Implausible::MeanTooFast { .. })
        ));
    }
}
