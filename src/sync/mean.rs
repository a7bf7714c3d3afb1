//! The quorum mean: what the server computes from every participant's latest
//! timestamped state, as the paper defines it, or with outliers left out
//! ([`MeanRule`]).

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

/// One participant's say in the mean.
#[derive(Debug, Clone, Copy)]
pub struct Contribution<'a> {
    /// Its latest state.
    pub state: &'a TimedState,
    /// How old (or new) the state may be and still count, seconds.
    pub stale_s: f64,
    /// Never left out as an outlier: the music's leader, which the group
    /// must follow however far away it is (after a seek, say).
    pub trusted: bool,
}

/// How the server makes the mean of the fresh states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MeanRule {
    /// The paper's: every fresh state counts alike.
    Paper,
    /// Every fresh state counts, but for those far from the rest: a state
    /// farther from the group's median point than the reach
    /// ([`OUTLIER_FACTOR`] times the median distance, and at least
    /// [`OUTLIER_FLOOR`]) weighs less, and past twice the reach nothing. An
    /// honest group contracts as the paper's does (while it converges the
    /// median distance is large and nobody is weighed out; once it is
    /// together everyone is within the reach), and one participant that
    /// sends a plausible lie (a fixed phase, the anti-phase, a walk or a
    /// speed of its own) counts only while it happens to be among the
    /// group, where its pull is bounded by the reach and the same for every
    /// member. A 10 % fast liar cannot drag the group: to hold it, its pull
    /// would have to reach a tenth of the circle's radius.
    #[default]
    Robust,
}

/// Below this many fresh states the mean is the paper's: among fewer, one
/// participant is a fifth of the group or more, and the median says little.
pub const ROBUST_MIN_MEMBERS: usize = 5;

/// A state farther than this many median distances from the median point
/// is an outlier.
pub const OUTLIER_FACTOR: f64 = 10.0;

/// Nobody within this distance of the median point (in the oscillator's
/// plane, where the unit circle is a cycle: 0.25 is a phase of about
/// 0.25 rad, 80 ms at T = 2 s) is an outlier.
pub const OUTLIER_FLOOR: f64 = 0.01;

/// The mean at time `at` over the states that are fresh, each given with
/// its own staleness limit: its time is within that limit of `at` (either
/// side: a clock far ahead is as suspect as one far behind). With the linear
/// prediction and [`MeanRule::Paper`] this is the paper's
/// m_x = mean(x_i + (time₂ − time₁(i))·ẋ_i), ṁ_x = mean(ẋ_i). Non-finite
/// states are skipped. With no fresh state, n is 0 and m = ṁ = 0; n counts
/// every fresh state, outliers included.
pub fn group_mean<'a>(
    contributions: impl IntoIterator<Item = Contribution<'a>>,
    at: f64,
    prediction: Prediction,
    rule: MeanRule,
) -> GroupMean {
    let fresh: Vec<(Vec2, Vec2, bool)> = contributions
        .into_iter()
        .filter(|c| {
            let s = c.state;
            (at - s.time).abs() <= c.stale_s && s.pos.is_finite() && s.vel.is_finite()
        })
        .map(|c| {
            let (p, v) = c.state.predicted(prediction, at);
            (p, v, c.trusted)
        })
        .collect();
    let reach = match rule {
        MeanRule::Robust if fresh.len() >= ROBUST_MIN_MEMBERS => outlier_reach(&fresh),
        _ => f64::INFINITY,
    };
    let centre = if reach.is_finite() {
        median_point(fresh.iter().map(|f| f.0))
    } else {
        Vec2::default()
    };
    let mut sum_pos = Vec2::default();
    let mut sum_vel = Vec2::default();
    let mut weights = 0.0;
    for &(p, v, trusted) in &fresh {
        // Full weight within the reach, none past twice it, and a straight
        // taper between, so that a state crossing the reach moves the mean
        // smoothly rather than in a jump.
        let w = if trusted || !reach.is_finite() {
            1.0
        } else {
            ((2.0 * reach - (p - centre).norm()) / reach).clamp(0.0, 1.0)
        };
        if !(w > 0.0) {
            continue;
        }
        sum_pos = sum_pos + p * w;
        sum_vel = sum_vel + v * w;
        weights += w;
    }
    let k = if weights > 0.0 { 1.0 / weights } else { 0.0 };
    GroupMean {
        time: at,
        pos: sum_pos * k,
        vel: sum_vel * k,
        // Every fresh member, outliers too: the gain N·ω·κ, and so the
        // honest group's contraction, is the paper's.
        n: u32::try_from(fresh.len()).unwrap_or(u32::MAX),
    }
}

/// The coordinate-wise median of `points`.
fn median_point(points: impl Iterator<Item = Vec2>) -> Vec2 {
    let (mut xs, mut ys): (Vec<f64>, Vec<f64>) = points.map(|p| (p.x, p.y)).unzip();
    Vec2::new(median(&mut xs), median(&mut ys))
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let k = v.len() / 2;
    v.select_nth_unstable_by(k, f64::total_cmp);
    v[k]
}

/// How far from the median point a state may lie and still count.
fn outlier_reach(fresh: &[(Vec2, Vec2, bool)]) -> f64 {
    let centre = median_point(fresh.iter().map(|f| f.0));
    let mut d: Vec<f64> = fresh.iter().map(|f| (f.0 - centre).norm()).collect();
    (OUTLIER_FACTOR * median(&mut d)).max(OUTLIER_FLOOR)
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
        let c = |state, stale_s| Contribution {
            state,
            stale_s,
            trusted: false,
        };
        let m = group_mean(
            [c(&a, 1.0), c(&b, 1.0), c(&old, 1.0)],
            10.2,
            Prediction::Linear,
            MeanRule::Paper,
        );
        assert_eq!(m.n, 2);
        // A limit of its own lets the old state count.
        let both = group_mean([c(&a, 1.0), c(&old, 2.5)], 10.2, Prediction::Linear, MeanRule::Paper);
        assert_eq!(both.n, 2);
        let m = group_mean(
            [c(&a, 1.0), c(&b, 1.0), c(&old, 1.0)],
            10.2,
            Prediction::Linear,
            MeanRule::Paper,
        );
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
        let one = Contribution {
            state: &bad,
            stale_s: 1.0,
            trusted: false,
        };
        let m = group_mean([one], 1.0, Prediction::Rotation, MeanRule::Robust);
        assert_eq!(m.n, 0);
        assert_eq!(m.pos, Vec2::default());
    }

    fn on_cycle(time: f64, phase: f64) -> TimedState {
        let pos = Vec2::from_phase(phase);
        TimedState {
            time,
            pos,
            vel: Vec2::new(-pos.y, pos.x) * std::f64::consts::PI,
        }
    }

    fn mean_of(states: &[TimedState], trusted: &[bool], rule: MeanRule) -> GroupMean {
        let c = states.iter().zip(trusted).map(|(state, &trusted)| Contribution {
            state,
            stale_s: 1.0,
            trusted,
        });
        group_mean(c, 5.0, Prediction::Rotation, rule)
    }

    /// A group scattered over 3 rad, as it starts: the robust mean is the
    /// paper's. Together, with one far liar: the liar leaves the mean but
    /// still counts in N; the leader, as far, stays in.
    #[test]
    fn the_robust_mean_leaves_out_the_far_and_only_them() {
        let scattered: Vec<TimedState> = (0..8).map(|i| on_cycle(5.0, 0.4 * f64::from(i))).collect();
        let trust = [false; 9];
        assert_eq!(
            mean_of(&scattered, &trust, MeanRule::Robust),
            mean_of(&scattered, &trust, MeanRule::Paper)
        );
        let mut lied: Vec<TimedState> = (0..8).map(|i| on_cycle(5.0, 1.0 + 0.001 * f64::from(i))).collect();
        lied.push(on_cycle(5.0, 1.0 + std::f64::consts::PI));
        let honest = mean_of(&lied[..8], &trust[..8], MeanRule::Paper);
        let robust = mean_of(&lied, &trust, MeanRule::Robust);
        assert!((robust.pos - honest.pos).norm() < 1e-12, "the liar moved the mean");
        assert_eq!(robust.n, 9);
        let paper = mean_of(&lied, &trust, MeanRule::Paper);
        assert!(
            (paper.pos - honest.pos).norm() > 0.1,
            "the paper's mean ignored the liar"
        );
        let mut leader = trust;
        leader[8] = true;
        let followed = mean_of(&lied, &leader, MeanRule::Robust);
        assert!((followed.pos - paper.pos).norm() < 1e-12, "the leader was left out");
    }
}
