//! Two groups bridged by one robot, in one process: each group a quorum
//! table of its own ([`QuorumTable`], the nodes' table) with its robots
//! ([`AgentCore`], the agents' core), and one robot whose state both tables
//! count and which takes the freshest of their two means (as a Zenoh robot
//! does) or only the first group's. The network is a fixed delay on the
//! states; the robots' loops, their sends and the tables' broadcasts run
//! at their own rates, each on its own phase, in virtual time.
//!
//! What it measures is the law of the bridged graph with the delays a show
//! has (docs/results.md, section j). Without delay, group A's mean phase a
//! obeys ȧ = Ω_A + ω κ (r − a) (each of its n robots is pulled by
//! (n + 1) ω κ (m_A − x), and the bridge r is one of the n + 1 in m_A), B's
//! alike, so the gap d = a − b closes at ω κ wherever the bridge sits. But
//! the robots' own states reach their mean τ late on average (the hold
//! between sends, the hold between broadcasts, the network), extrapolated
//! along the free flow: the group's slow drift towards the bridge, which is
//! no part of the free flow, is missing from the mean by τ times its rate,
//! and the n robots' weight in it pulls each robot back by n ω κ τ ȧ. So
//! ȧ − Ω_A = ω κ (r − a) / (1 + n ω κ τ): the gap closes at
//! [`closing_rate_theory`], slower the larger the group.

use std::collections::VecDeque;

use crate::protocol::{Drives, MeanMsg, Message, Role, StateMsg};
use crate::quorum::QuorumTable;
use crate::robot::AgentCore;
use crate::sync::{phase_spread, wrap_angle, MeanRule, Prediction};

/// Which mean the bridge pulls with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BridgeTakes {
    /// The one stamped latest of the two (a Zenoh robot's rule).
    Freshest,
    /// Only group A's: it sits on A and pulls B by its state alone.
    GroupA,
}

/// One experiment.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// Robots in each group (the bridge besides).
    pub group: usize,
    /// The robots' loop rate, their state send rate and the tables'
    /// broadcast rate, Hz.
    pub loop_hz: f64,
    pub send_hz: f64,
    pub broadcast_hz: f64,
    /// How late every state reaches its table, s.
    pub delay_s: f64,
    pub takes: BridgeTakes,
    pub kappa: f64,
    /// The bridge joins then, and the run ends at `seconds`, s.
    pub bridge_at_s: f64,
    pub seconds: f64,
}

impl Default for BridgeConfig {
    /// The `chorus bench zenoh --bridge` show's rates: loops at 100 Hz,
    /// states and means at 50 Hz.
    fn default() -> Self {
        Self {
            group: 12,
            loop_hz: 100.0,
            send_hz: 50.0,
            broadcast_hz: 50.0,
            delay_s: 0.0,
            takes: BridgeTakes::Freshest,
            kappa: 1.0,
            bridge_at_s: 6.0,
            seconds: 13.0,
        }
    }
}

/// The nominal period, s, and the spread of the robots' periods about it
/// (± this share), as in `chorus bench zenoh`.
pub const PERIOD_S: f64 = 2.0;
pub const PERIOD_SPREAD: f64 = 0.004;
/// The groups' phases before the bridge, rad: far enough apart to watch
/// the gap close, short of the antiphase that would stall it.
pub const GROUP_PHASES: [f64; 2] = [0.0, 1.2];

impl BridgeConfig {
    /// The mean age τ of a robot's own state in the mean it pulls with:
    /// half the hold between sends, half the hold between broadcasts, and
    /// the network's delay.
    pub fn state_age_s(&self) -> f64 {
        0.5 / self.send_hz + 0.5 / self.broadcast_hz + self.delay_s
    }

    /// Robot k's period of the 2·group: spread evenly over ± PERIOD_SPREAD.
    pub fn period_of(&self, k: usize) -> f64 {
        period_of(k, 2 * self.group)
    }
}

/// Robot k's period of n: spread evenly over ± [`PERIOD_SPREAD`].
pub fn period_of(k: usize, n: usize) -> f64 {
    let share = if n > 1 {
        2.0 * k as f64 / (n - 1) as f64 - 1.0
    } else {
        0.0
    };
    PERIOD_S * (1.0 + PERIOD_SPREAD * share)
}

/// The rate the gap between two groups of `group` robots bridged by one
/// closes at, 1/s: ω κ / (1 + n ω κ τ), with τ the mean age of a robot's
/// own state in its group's mean (the module's notes derive it).
pub fn closing_rate_theory(group: usize, omega: f64, kappa: f64, state_age_s: f64) -> f64 {
    omega * kappa / (1.0 + group as f64 * omega * kappa * state_age_s)
}

/// The gap between the groups' mean phases (a − b, rad) against time (s):
/// its steady value (the median over the last `tail_s`) and the rate it
/// closed at after `from_s`, a least-squares fit of ln |d − steady| over
/// its first passage from 0.5 to 0.01 rad off steady (NaN with fewer than
/// three points). With the number of points fitted.
pub fn fit_closing(gaps: &[(f64, f64)], from_s: f64, tail_s: f64) -> (f64, f64, usize) {
    let end = gaps.last().map_or(f64::NAN, |g| g.0);
    let mut tail: Vec<f64> = gaps.iter().filter(|g| g.0 >= end - tail_s).map(|g| g.1).collect();
    tail.sort_by(f64::total_cmp);
    let steady = tail.get(tail.len() / 2).copied().unwrap_or(f64::NAN);
    let points: Vec<(f64, f64)> = gaps
        .iter()
        .filter(|g| g.0 >= from_s)
        .take_while(|g| (g.1 - steady).abs() > 0.01)
        .filter(|g| (g.1 - steady).abs() < 0.5)
        .map(|g| (g.0, (g.1 - steady).abs().ln()))
        .collect();
    let m = points.len() as f64;
    let (st, sy) = points.iter().fold((0.0, 0.0), |(a, b), p| (a + p.0, b + p.1));
    let (mt, my) = (st / m, sy / m);
    let (num, den) = points.iter().fold((0.0, 0.0), |(n, d), p| {
        (n + (p.0 - mt) * (p.1 - my), d + (p.0 - mt).powi(2))
    });
    let rate = if points.len() >= 3 && den > 0.0 {
        -num / den
    } else {
        f64::NAN
    };
    (steady, rate, points.len())
}

/// What one experiment measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BridgeRun {
    /// The gap's steady value and the theory's, rad.
    pub steady_gap_rad: f64,
    pub steady_gap_theory_rad: f64,
    /// The rate it closed at and the theory's ([`closing_rate_theory`]),
    /// 1/s, with ω κ (the theory without delay) for comparison.
    pub rate_per_s: f64,
    pub rate_theory_per_s: f64,
    pub omega_kappa: f64,
    /// Points in the fit.
    pub fitted: usize,
    /// Where the bridge sat, (r − b)/(a − b), the median while the gap was
    /// over 0.1 rad.
    pub bridge_place: f64,
}

/// Virtual time's step, s: every rate's period is a whole number of them
/// or near it.
const DT: f64 = 1e-4;
/// Table ids: the bridge's.
const BRIDGE_ID: u64 = u64::MAX;

/// Runs one experiment.
pub fn run(config: &BridgeConfig) -> BridgeRun {
    let n = config.group;
    let hello = |name: String| Message::Hello {
        name,
        role: Role::Robot,
        drives: Drives::Sim,
    };
    let group_of = |k: usize| usize::from(k >= n);
    // Virtual time starts at 1 000 s (any shared clock reading will do).
    let t0 = 1000.0;
    let mut robots: Vec<AgentCore> = (0..2 * n)
        .map(|k| {
            let phase = GROUP_PHASES[group_of(k)] + 0.3 * (k as f64 * 2.399_963).sin();
            AgentCore::new(config.period_of(k), phase, t0)
        })
        .collect();
    let mut tables = [(); 2].map(|()| {
        let mut t = QuorumTable::new(config.kappa, 1.0, Prediction::Linear, None);
        t.mean_rule = MeanRule::Paper;
        t
    });
    for (k, _) in robots.iter().enumerate() {
        let table = &mut tables[group_of(k)];
        table.connect(k as u64);
        table.handle(k as u64, hello(format!("r{k}")), t0);
    }
    let omega = std::f64::consts::TAU / PERIOD_S;
    let bridge_t0 = t0 + config.bridge_at_s;
    // It starts halfway, at the phase the groups' starting phases have
    // come round to (a whole number of periods later, as in the bench).
    let mut bridge = AgentCore::new(PERIOD_S, 0.5 * (GROUP_PHASES[0] + GROUP_PHASES[1]), bridge_t0);
    let mut bridge_joined = false;
    // Each clock on a phase of its own, spread by the golden ratio.
    let spread = |k: usize, salt: f64, hz: f64| ((k as f64 + salt) * 0.618_034).fract() / hz;
    let mut next_loop: Vec<f64> = (0..2 * n).map(|k| t0 + spread(k, 0.1, config.loop_hz)).collect();
    let mut next_send: Vec<f64> = (0..2 * n).map(|k| t0 + spread(k, 0.7, config.send_hz)).collect();
    let mut next_broadcast = [0, 1].map(|g| t0 + spread(g, 0.3, config.broadcast_hz));
    let mut bridge_loop = bridge_t0;
    let mut bridge_send = bridge_t0 + spread(0, 0.5, config.send_hz);
    // States on their way: when each arrives, to which table, from whom.
    let mut in_flight: VecDeque<(f64, usize, u64, StateMsg)> = VecDeque::new();
    let mut answers: [Option<MeanMsg>; 2] = [None, None];
    let mut bridge_answer: Option<MeanMsg> = None;
    let mut gaps: Vec<(f64, f64)> = Vec::new();
    let mut places: Vec<f64> = Vec::new();
    let mut next_sample = t0 + 1.0;
    let steps = (config.seconds / DT).round() as u64;
    for step in 1..=steps {
        let t = t0 + step as f64 * DT;
        for (k, robot) in robots.iter_mut().enumerate() {
            if t >= next_loop[k] {
                robot.step(t, answers[group_of(k)].as_ref());
                next_loop[k] += 1.0 / config.loop_hz;
            }
            if t >= next_send[k] {
                in_flight.push_back((t + config.delay_s, group_of(k), k as u64, robot.state_msg()));
                next_send[k] += 1.0 / config.send_hz;
            }
        }
        if t >= bridge_t0 {
            if !bridge_joined {
                bridge_joined = true;
                for table in &mut tables {
                    table.connect(BRIDGE_ID);
                    table.handle(BRIDGE_ID, hello("bridge".into()), t);
                }
            }
            if t >= bridge_loop {
                let answer = match config.takes {
                    BridgeTakes::Freshest => bridge_answer,
                    BridgeTakes::GroupA => answers[0],
                };
                bridge.step(t, answer.as_ref());
                bridge_loop += 1.0 / config.loop_hz;
            }
            if t >= bridge_send {
                for g in 0..2 {
                    in_flight.push_back((t + config.delay_s, g, BRIDGE_ID, bridge.state_msg()));
                }
                bridge_send += 1.0 / config.send_hz;
            }
        }
        while in_flight.front().is_some_and(|s| s.0 <= t) {
            if let Some((_, g, id, state)) = in_flight.pop_front() {
                tables[g].handle(id, Message::State(state), t);
            }
        }
        for g in 0..2 {
            if t >= next_broadcast[g] {
                let mean = tables[g].mean(t);
                answers[g] = Some(mean);
                if bridge_answer.is_none_or(|held| mean.time > held.time) {
                    bridge_answer = Some(mean);
                }
                next_broadcast[g] += 1.0 / config.broadcast_hz;
            }
        }
        if t >= next_sample {
            next_sample += 0.01;
            let mean_phase = |g: usize| {
                let phases: Vec<f64> = robots
                    .iter()
                    .enumerate()
                    .filter(|(k, _)| group_of(*k) == g)
                    .map(|(_, r)| r.oscillator().phase())
                    .collect();
                phase_spread(&phases, omega).mean_phase
            };
            let (a, b) = (mean_phase(0), mean_phase(1));
            let d = wrap_angle(a - b);
            gaps.push((t - t0, d));
            if bridge_joined && d.abs() > 0.1 {
                places.push(wrap_angle(bridge.oscillator().phase() - b) / d);
            }
        }
    }
    let (steady, rate, fitted) = fit_closing(&gaps, config.bridge_at_s, 3.0);
    places.sort_by(f64::total_cmp);
    let speed = |g: usize| {
        (0..2 * n)
            .filter(|&k| group_of(k) == g)
            .map(|k| std::f64::consts::TAU / config.period_of(k))
            .sum::<f64>()
            / n as f64
    };
    let rate_theory = closing_rate_theory(n, omega, config.kappa, config.state_age_s());
    BridgeRun {
        steady_gap_rad: steady,
        steady_gap_theory_rad: (speed(0) - speed(1)) / rate_theory,
        rate_per_s: rate,
        rate_theory_per_s: rate_theory,
        omega_kappa: omega * config.kappa,
        fitted,
        bridge_place: places.get(places.len() / 2).copied().unwrap_or(f64::NAN),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fast(group: usize, delay_s: f64, takes: BridgeTakes) -> BridgeConfig {
        BridgeConfig {
            group,
            loop_hz: 1000.0,
            send_hz: 1000.0,
            broadcast_hz: 1000.0,
            delay_s,
            takes,
            ..BridgeConfig::default()
        }
    }

    /// The rate within `share` of the law's; the steady gap, which also
    /// feels the bridge's own speed and the free-flow extrapolation of
    /// speeds that are not the group's, within 20 %.
    fn within(run: &BridgeRun, share: f64) -> bool {
        (run.rate_per_s / run.rate_theory_per_s - 1.0).abs() <= share
            && (run.steady_gap_rad / run.steady_gap_theory_rad - 1.0).abs() <= 0.2
    }

    /// With states and means nearly instant the gap closes at the paper's
    /// ω κ, wherever the bridge sits.
    #[test]
    fn without_delay_two_bridged_groups_close_at_omega_kappa() {
        for takes in [BridgeTakes::Freshest, BridgeTakes::GroupA] {
            let run = run(&fast(12, 0.0, takes));
            assert!(run.fitted > 50, "{run:?}");
            assert!(
                (run.rate_per_s / run.omega_kappa - 1.0).abs() < 0.05,
                "{takes:?}: {run:?}"
            );
            assert!(within(&run, 0.05), "{takes:?}: {run:?}");
        }
    }

    /// A delay slows the closing by 1 + n ω κ τ: the larger group slower,
    /// and each as the law says. The rates measured here: 2.62 /s for
    /// three robots a group, 1.74 /s for twelve, at τ = 21 ms.
    #[test]
    fn a_delay_slows_the_closing_by_the_group_s_own_weight() {
        let small = run(&fast(3, 0.02, BridgeTakes::GroupA));
        let large = run(&fast(12, 0.02, BridgeTakes::Freshest));
        for r in [&small, &large] {
            assert!(within(r, 0.05), "{r:?}");
        }
        assert!(large.rate_per_s < 0.75 * small.rate_per_s, "{small:?} {large:?}");
    }
}
