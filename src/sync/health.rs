//! A show's health at a glance (pure): from the phases the operator sees,
//! one state (gathering, converging, in sync, degraded, split, stopped),
//! the group's widest gap, each robot's error against the leader, and the
//! clusters a split leaves.

/// What the show is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShowState {
    /// No robot dancing yet.
    Gathering,
    /// Not together yet, and it has not been for long: robots joined or the
    /// show began within [`Thresholds::converge_s`].
    Converging,
    /// Every fresh robot within [`Thresholds::in_sync_ms`] of the others
    /// and of the leader.
    InSync,
    /// Together no more, for longer than a convergence takes.
    Degraded,
    /// Two groups or more of at least two robots each, more than
    /// [`Thresholds::split_ms`] apart from one another.
    Split,
    /// The leader (the music) is paused or gone silent.
    Stopped,
    /// The operator's emergency stop holds: every robot at its safe rest
    /// (the console says so; the phases cannot).
    Halted,
}

impl ShowState {
    /// The word the console shows.
    pub fn word(self) -> &'static str {
        match self {
            Self::Gathering => "gathering",
            Self::Converging => "converging",
            Self::InSync => "in sync",
            Self::Degraded => "degraded",
            Self::Split => "split",
            Self::Stopped => "stopped",
            Self::Halted => "halted",
        }
    }
}

/// Where the states change (docs/operator.md gives them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
    /// In sync: the widest gap, and every robot's error against the
    /// leader, under this, ms.
    pub in_sync_ms: f64,
    /// A gap between neighbouring phases wider than this parts two
    /// clusters, ms.
    pub split_ms: f64,
    /// How long a convergence may take before "not in sync" is degraded, s.
    pub converge_s: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self {
            in_sync_ms: 10.0,
            split_ms: 100.0,
            converge_s: 5.0,
        }
    }
}

/// One robot as the assessment sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dancer {
    /// Its phase, rad.
    pub phase: f64,
    /// Heard from lately.
    pub fresh: bool,
}

/// The assessment of one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Health {
    /// The state.
    pub state: ShowState,
    /// The widest gap among the fresh robots, ms (`None`: fewer than one).
    pub widest_ms: Option<f64>,
    /// The largest error of a fresh robot against the leader, ms (`None`:
    /// no leader).
    pub leader_error_ms: Option<f64>,
    /// Each cluster's robots (indices into the dancers given), largest
    /// first; one cluster unless split.
    pub clusters: Vec<Vec<usize>>,
}

/// The fresh dancers' clusters on the circle: parted wherever two
/// neighbouring phases are more than `split_rad` apart (on a circle one
/// group leaves one such gap, the empty arc; k groups leave k).
pub fn clusters(dancers: &[Dancer], split_rad: f64) -> Vec<Vec<usize>> {
    let tau = std::f64::consts::TAU;
    let mut fresh: Vec<(f64, usize)> = dancers
        .iter()
        .enumerate()
        .filter(|(_, d)| d.fresh && d.phase.is_finite())
        .map(|(i, d)| (d.phase.rem_euclid(tau), i))
        .collect();
    if fresh.is_empty() {
        return Vec::new();
    }
    fresh.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = fresh.len();
    // Gaps after each point (the last one wraps to the first).
    let wide: Vec<usize> = (0..n)
        .filter(|&i| {
            let next = if i + 1 < n { fresh[i + 1].0 } else { fresh[0].0 + tau };
            next - fresh[i].0 > split_rad
        })
        .collect();
    if wide.len() <= 1 {
        return vec![fresh.iter().map(|f| f.1).collect()];
    }
    let mut out: Vec<Vec<usize>> = Vec::new();
    for (k, &end) in wide.iter().enumerate() {
        let start = (wide[(k + wide.len() - 1) % wide.len()] + 1) % n;
        let mut group = Vec::new();
        let mut i = start;
        loop {
            group.push(fresh[i].1);
            if i == end {
                break;
            }
            i = (i + 1) % n;
        }
        out.push(group);
    }
    out.sort_by_key(|c| std::cmp::Reverse(c.len()));
    out
}

/// Follows the show's health over time (the state needs to know how long
/// the group has been apart).
#[derive(Debug, Clone)]
pub struct Monitor {
    /// Where the states change.
    pub thresholds: Thresholds,
    /// When robots last came (the show's start, a join).
    settling_since: Option<f64>,
    /// It has been in sync since they came: a gap now is a degradation.
    was_in_sync: bool,
    members: usize,
}

impl Monitor {
    /// A monitor with `thresholds`.
    pub fn new(thresholds: Thresholds) -> Self {
        Self {
            thresholds,
            settling_since: None,
            was_in_sync: false,
            members: 0,
        }
    }

    /// The health at time `now` (s, any clock that moves forward) of
    /// `dancers` at speed `omega`, with the leader's phase (`None`: no
    /// leader) and whether it is playing.
    pub fn assess(&mut self, now: f64, dancers: &[Dancer], omega: f64, leader: Option<(f64, bool)>) -> Health {
        let th = self.thresholds;
        let to_ms = 1000.0 / omega;
        let fresh: Vec<f64> = dancers.iter().filter(|d| d.fresh).map(|d| d.phase).collect();
        let spread = (!fresh.is_empty()).then(|| super::phase_spread(&fresh, omega).max_ms);
        let leader_error_ms = leader.and_then(|(l, _)| {
            fresh
                .iter()
                .map(|p| (super::wrap_angle(p - l) * to_ms).abs())
                .fold(None, |m: Option<f64>, e| Some(m.map_or(e, |m| m.max(e))))
        });
        let groups = clusters(dancers, th.split_ms / to_ms);
        let together = spread.is_some_and(|w| w <= th.in_sync_ms) && leader_error_ms.is_none_or(|e| e <= th.in_sync_ms);
        // A robot that came, or the first robots: the clock of a
        // convergence starts again.
        if fresh.len() > self.members || self.settling_since.is_none() {
            self.settling_since = Some(now);
            self.was_in_sync = false;
        }
        self.members = fresh.len();
        self.was_in_sync |= together;
        let settling = !self.was_in_sync && self.settling_since.is_some_and(|s| now - s <= th.converge_s);
        let state = if fresh.is_empty() {
            self.settling_since = None;
            ShowState::Gathering
        } else if leader.is_some_and(|(_, playing)| !playing) {
            ShowState::Stopped
        } else if groups.iter().filter(|g| g.len() >= 2).count() >= 2 {
            // Two groups of two or more: a robot alone apart is one out of
            // sync (degraded), a scatter is a convergence.
            ShowState::Split
        } else if together {
            ShowState::InSync
        } else if settling {
            ShowState::Converging
        } else {
            ShowState::Degraded
        };
        Health {
            state,
            widest_ms: spread,
            leader_error_ms,
            clusters: groups,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn at(phases: &[f64]) -> Vec<Dancer> {
        phases.iter().map(|&phase| Dancer { phase, fresh: true }).collect()
    }

    /// T = 2 s: 1 ms is π/1000 rad.
    const MS: f64 = PI / 1000.0;

    #[test]
    fn two_groups_half_a_cycle_apart_are_a_split_and_one_across_the_wrap_is_not() {
        let split = at(&[0.0, 2.0 * MS, PI, PI + 3.0 * MS, -MS]);
        let c = clusters(&split, 100.0 * MS);
        assert_eq!(c.len(), 2, "{c:?}");
        assert_eq!(c[0].len(), 3, "the larger first: {c:?}");
        let one = at(&[PI - MS, -PI + MS, PI - 4.0 * MS]);
        assert_eq!(clusters(&one, 100.0 * MS).len(), 1);
        assert!(clusters(&[], 1.0).is_empty());
    }

    #[test]
    fn the_state_follows_the_group() {
        let mut m = Monitor::new(Thresholds::default());
        assert_eq!(m.assess(0.0, &[], PI, None).state, ShowState::Gathering);
        // Apart, just come: converging; still apart 6 s on: degraded.
        let apart = at(&[0.0, 30.0 * MS]);
        assert_eq!(m.assess(1.0, &apart, PI, None).state, ShowState::Converging);
        assert_eq!(m.assess(4.0, &apart, PI, None).state, ShowState::Converging);
        assert_eq!(m.assess(7.0, &apart, PI, None).state, ShowState::Degraded);
        // Together: in sync, with the widest gap in ms.
        let h = m.assess(8.0, &at(&[0.0, 4.0 * MS]), PI, None);
        assert_eq!(h.state, ShowState::InSync);
        assert!((h.widest_ms.expect("gap") - 4.0).abs() < 1e-9);
        // Together with each other but 683 ms behind the music, after
        // having been in sync: degraded at once.
        let behind = m.assess(9.0, &at(&[0.0, MS]), PI, Some((683.0 * MS, true)));
        assert_eq!(behind.state, ShowState::Degraded);
        assert!((behind.leader_error_ms.expect("leader") - 683.0).abs() < 1e-6);
        // Half a cycle apart: split; one robot alone apart is not a split;
        // the music paused: stopped.
        assert_eq!(
            m.assess(16.0, &at(&[0.0, PI, MS, PI + MS]), PI, None).state,
            ShowState::Split
        );
        let mut lone = Monitor::new(Thresholds::default());
        lone.assess(0.0, &at(&[0.0, PI, MS]), PI, None);
        assert_eq!(
            lone.assess(6.0, &at(&[0.0, PI, MS]), PI, None).state,
            ShowState::Degraded
        );
        assert_eq!(
            m.assess(17.0, &at(&[0.0, MS]), PI, Some((0.0, false))).state,
            ShowState::Stopped
        );
        // A robot that comes starts a convergence again.
        let mut m = Monitor::new(Thresholds::default());
        m.assess(0.0, &at(&[0.0]), PI, None);
        assert_eq!(
            m.assess(20.0, &at(&[0.0, 40.0 * MS]), PI, None).state,
            ShowState::Converging
        );
    }
}
