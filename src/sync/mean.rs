//! The quorum mean: what the server computes from every participant's latest
//! timestamped state, exactly as the paper defines it.

use super::oscillator::Vec2;
use super::prediction::Prediction;

/// A participant's state as it travels: the time it was computed (seconds on
/// the shared clock), the state and its free-flow derivative.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedState {
    /// Time of the computation, seconds since the Unix epoch.
    pub time: f64,
    /// The state X.
    pub pos: Vec2,
    /// Its derivative Ẋ (the free flow at X).
    pub vel: Vec2,
}

impl TimedState {
    /// This state predicted at time `at`.
    pub fn predicted(&self, prediction: Prediction, at: f64) -> (Vec2, Vec2) {
        prediction.extrapolate(self.pos, self.vel, at - self.time)
    }
}

/// The group mean at a common time, as the server broadcasts it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroupMean {
    /// The common time the mean was evaluated at (the server's time₂).
    pub time: f64,
    /// m = (m_x, m_y).
    pub pos: Vec2,
    /// ṁ = (ṁ_x, ṁ_y).
    pub vel: Vec2,
    /// Number of fresh participants that went into it.
    pub n: u32,
}

impl GroupMean {
    /// The mean carried to time `at` (a follower wants it at the time of the
    /// state it is about to step).
    pub fn predicted(&self, prediction: Prediction, at: f64) -> Vec2 {
        prediction.extrapolate(self.pos, self.vel, at - self.time).0
    }
}

/// The mean at time `at` over the states that are fresh, each given with
/// its own staleness limit: its time is within that limit of `at` (either
/// side: a clock far ahead is as suspect as one far behind). With the linear
/// prediction this is the paper's m_x = mean(x_i + (time₂ − time₁(i))·ẋ_i),
/// ṁ_x = mean(ẋ_i). Non-finite states are skipped. With no fresh state, n is
/// 0 and m = ṁ = 0.
pub fn group_mean<'a>(
    states: impl IntoIterator<Item = (&'a TimedState, f64)>,
    at: f64,
    prediction: Prediction,
) -> GroupMean {
    let mut sum_pos = Vec2::default();
    let mut sum_vel = Vec2::default();
    let mut n = 0u32;
    for (s, stale_s) in states {
        let age = at - s.time;
        if !(age.abs() <= stale_s) || !s.pos.is_finite() || !s.vel.is_finite() {
            continue;
        }
        let (p, v) = s.predicted(prediction, at);
        sum_pos = sum_pos + p;
        sum_vel = sum_vel + v;
        n += 1;
    }
    let k = if n == 0 { 0.0 } else { 1.0 / f64::from(n) };
    GroupMean {
        time: at,
        pos: sum_pos * k,
        vel: sum_vel * k,
        n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_definition_with_stale_states_dropped() {
        let a = TimedState {
            time: 10.0,
            pos: Vec2::new(1.0, 0.0),
            vel: Vec2::new(0.0, 2.0),
        };
        let b = TimedState {
            time: 10.1,
            pos: Vec2::new(0.0, 1.0),
            vel: Vec2::new(-2.0, 0.0),
        };
        let old = TimedState {
            time: 8.0,
            pos: Vec2::new(5.0, 5.0),
            vel: Vec2::new(0.0, 0.0),
        };
        let m = group_mean([(&a, 1.0), (&b, 1.0), (&old, 1.0)], 10.2, Prediction::Linear);
        assert_eq!(m.n, 2);
        // A limit of its own lets the old state count.
        assert_eq!(group_mean([(&a, 1.0), (&old, 2.5)], 10.2, Prediction::Linear).n, 2);
        let m = group_mean([(&a, 1.0), (&b, 1.0), (&old, 1.0)], 10.2, Prediction::Linear);
        assert_eq!(m.n, 2);
        // x: (1 + 0.2·0 + 0 + 0.1·(−2)) / 2 = 0.4 ; y: (0 + 0.2·2 + 1 + 0) / 2 = 0.7
        assert!((m.pos.x - 0.4).abs() < 1e-12);
        assert!((m.pos.y - 0.7).abs() < 1e-12);
        assert_eq!(m.vel, Vec2::new(-1.0, 1.0));
    }

    #[test]
    fn empty_and_non_finite() {
        let bad = TimedState {
            time: 1.0,
            pos: Vec2::new(f64::NAN, 0.0),
            vel: Vec2::default(),
        };
        let m = group_mean([(&bad, 1.0)], 1.0, Prediction::Rotation);
        assert_eq!(m.n, 0);
        assert_eq!(m.pos, Vec2::default());
    }
}
