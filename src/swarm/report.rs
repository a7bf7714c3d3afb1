//! What a swarm run tells: the figures people and tools read.

use serde::Serialize;

use super::{lag_ms, SeriesPoint, SwarmConfig};
use crate::sync::wrap_angle;

/// Message counts over the run, both directions.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Messages {
    /// Messages put on the network.
    pub sent: u64,
    /// Messages that arrived and were used.
    pub delivered: u64,
    /// Lost, cut off by a partition, or sent to a server that was gone.
    pub dropped: u64,
}

/// One event and how long the group took to recover from it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EventReport {
    /// When it began, s.
    pub t_s: f64,
    /// `fall`, `leave`, `join`, `outage`, `kappa` or `partition`.
    pub kind: String,
    /// The robot concerned, if one.
    pub robot: Option<String>,
    /// From the end of the disruption (the event itself, or the end of an
    /// outage or partition) until the widest gap is under epsilon with every
    /// expected robot present and stays there until the next event, held at
    /// least the report's `hold_s`; `None` if it never does.
    pub recovery_s: Option<f64>,
}

/// The report of `chorus swarm` (`--json` prints it as is).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// Followers in the scenario (the leader apart).
    pub robots: usize,
    /// Simulated time, s.
    pub duration_s: f64,
    /// Time until the widest gap stays under epsilon, held at least
    /// `hold_s`, in the first segment (up to `first_event_s`); `None` if it
    /// never does ("not converged").
    pub convergence_s: Option<f64>,
    /// The epsilon used, ms.
    pub epsilon_ms: f64,
    /// How long the gap must stay under epsilon to count as converged (or
    /// recovered), s.
    pub hold_s: f64,
    /// Where the first segment ends, s: the first event, or the end of the
    /// run.
    pub first_event_s: f64,
    /// RMS deviation over the last half, ms.
    pub steady_spread_rms_ms: f64,
    /// Widest gap over the last half, ms.
    pub steady_spread_max_ms: f64,
    /// Mean order parameter r over the last half.
    pub order_parameter_mean: f64,
    /// The followers' phase speed over the last half against ω, %.
    pub tempo_error_percent: f64,
    /// How far the followers' mean phase is behind the leader over the last
    /// half, ms (with a leader).
    pub leader_lag_ms: Option<f64>,
    /// Every event with its recovery.
    pub events: Vec<EventReport>,
    /// Message counts.
    pub messages: Messages,
    /// The measured contraction rate, 1/s: the slope of ln(widest gap)
    /// while the gap falls from half its start to its floor (1 µs, or three
    /// times the steady widest gap), before the first event; `None` without
    /// such a stretch of at least five samples. Theory: at least ω(Nκ − 1)
    /// from anywhere, ωNκ near the limit cycle.
    pub contraction_rate_per_s: Option<f64>,
}

pub(super) fn build(
    config: &SwarmConfig,
    omega: f64,
    followers: usize,
    series: &[SeriesPoint],
    mut events: Vec<EventReport>,
    messages: Messages,
) -> Report {
    let eps = config.epsilon_ms;
    let end = config.duration_s;
    let first_event = config.events.iter().map(|e| e.start()).fold(end, f64::min);
    let settled_from = |from: f64, to: f64, members: usize| -> Option<f64> {
        // The window ends just before the next event (at which the group
        // changes); the gap must stay under epsilon, with every expected
        // robot there, for the hold before it.
        let window = series.iter().filter(|p| p.t >= from && (p.t < to || to >= end));
        crate::analysis::settled_at(
            window.map(|p| (p.t, p.max_ms < eps && p.members >= members)),
            config.hold_s,
        )
    };
    let members_at = |t: f64| {
        series
            .iter()
            .rev()
            .find(|p| p.t < t)
            .map(|p| p.members)
            .unwrap_or(followers)
    };
    let convergence_s = settled_from(0.0, first_event, members_at(first_event).min(followers).max(1));

    let starts: Vec<f64> = events.iter().map(|e| e.t_s).collect();
    for e in events.iter_mut() {
        let spec = config.events.iter().find(|s| s.start() == e.t_s && s.kind() == e.kind);
        let reference = match spec {
            Some(super::Event::Outage { to, .. }) | Some(super::Event::Partition { to, .. }) => *to,
            _ => e.t_s,
        };
        let next = starts
            .iter()
            .copied()
            .filter(|&s| s > e.t_s)
            .fold(end, f64::min)
            .max(reference);
        let before = members_at(e.t_s);
        let expected = match e.kind.as_str() {
            "leave" => before.saturating_sub(1),
            "join" => before + 1,
            _ => before,
        };
        e.recovery_s = settled_from(reference, next, expected.max(1)).map(|t| t - reference);
    }

    let half: Vec<&SeriesPoint> = series.iter().filter(|p| p.t >= end / 2.0).collect();
    let n = half.len().max(1) as f64;
    let steady_spread_rms_ms = (half.iter().map(|p| p.rms_ms * p.rms_ms).sum::<f64>() / n).sqrt();
    let steady_spread_max_ms = half.iter().map(|p| p.max_ms).fold(0.0, f64::max);
    let order_parameter_mean = half.iter().map(|p| p.order).sum::<f64>() / n;
    let tempo_error_percent = match (half.first(), half.last()) {
        (Some(a), Some(b)) if b.t > a.t => {
            let mut turned = 0.0;
            for w in half.windows(2) {
                turned += wrap_angle(w[1].mean_phase - w[0].mean_phase);
            }
            (turned / (b.t - a.t) / omega - 1.0) * 100.0
        }
        _ => 0.0,
    };
    let lags: Vec<f64> = half
        .iter()
        .filter_map(|p| p.leader_phase.map(|l| lag_ms(l, p.mean_phase, omega)))
        .collect();
    let leader_lag_ms = (!lags.is_empty()).then(|| lags.iter().sum::<f64>() / lags.len() as f64);
    let contraction_rate_per_s = contraction_rate(series, first_event, steady_spread_max_ms);
    Report {
        robots: followers,
        duration_s: end,
        convergence_s,
        epsilon_ms: eps,
        hold_s: config.hold_s,
        first_event_s: first_event,
        steady_spread_rms_ms,
        steady_spread_max_ms,
        order_parameter_mean,
        tempo_error_percent,
        leader_lag_ms,
        events,
        messages,
        contraction_rate_per_s,
    }
}

/// Least-squares slope of ln(widest gap) over the stretch where it falls
/// from half its first value to its floor (1 µs, or three times the steady
/// widest gap when clocks or noise hold it higher), before `until`;
/// negated. `None` when it never gets there.
fn contraction_rate(series: &[SeriesPoint], until: f64, steady_max_ms: f64) -> Option<f64> {
    let start = series.first()?.max_ms;
    let floor = (3.0 * steady_max_ms).max(1e-3);
    if !(floor < start / 4.0) {
        return None;
    }
    let from = series.iter().position(|p| p.max_ms < start / 2.0)?;
    let to = from + series[from..].iter().position(|p| p.max_ms < floor)?;
    if series[to].t > until {
        return None;
    }
    let pts: Vec<(f64, f64)> = series[from..to]
        .iter()
        .filter(|p| p.max_ms > 0.0)
        .map(|p| (p.t, p.max_ms.ln()))
        .collect();
    if pts.len() < 5 {
        return None;
    }
    let n = pts.len() as f64;
    let (mt, my) = pts.iter().fold((0.0, 0.0), |(a, b), (t, y)| (a + t / n, b + y / n));
    let (sxy, sxx) = pts.iter().fold((0.0, 0.0), |(a, b), (t, y)| {
        (a + (t - mt) * (y - my), b + (t - mt) * (t - mt))
    });
    (sxx > 0.0).then(|| -sxy / sxx)
}

/// Writes the time series as CSV: `t_s,members,rms_ms,max_ms,order,mean_phase_rad,leader_phase_rad`
/// (the last empty without a leader). Written to a temporary file, then renamed.
pub fn write_series_csv(path: &std::path::Path, series: &[SeriesPoint]) -> std::io::Result<()> {
    use std::fmt::Write as _;
    let mut s = String::from("t_s,members,rms_ms,max_ms,order,mean_phase_rad,leader_phase_rad\n");
    for p in series {
        let leader = p.leader_phase.map(|l| l.to_string()).unwrap_or_default();
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{}",
            p.t, p.members, p.rms_ms, p.max_ms, p.order, p.mean_phase, leader
        );
    }
    crate::fsutil::write_atomic(path, s.as_bytes())
}

impl Report {
    /// The report for people.
    pub fn text(&self) -> String {
        let mut s = String::new();
        s += &format!("robots: {}   simulated: {} s\n", self.robots, self.duration_s);
        let segment = if self.first_event_s < self.duration_s {
            format!("before the first event at {:.2} s", self.first_event_s)
        } else {
            "over the run".to_string()
        };
        s += &match self.convergence_s {
            Some(c) => format!(
                "converged {segment} (widest gap < {} ms, held ≥ {} s): after {c:.3} s\n",
                self.epsilon_ms, self.hold_s
            ),
            None => format!(
                "not converged {segment} (widest gap < {} ms, held ≥ {} s)\n",
                self.epsilon_ms, self.hold_s
            ),
        };
        s += &format!(
            "steady spread (last half): rms {:.3} ms, max {:.3} ms; order parameter r = {:.6}\n",
            self.steady_spread_rms_ms, self.steady_spread_max_ms, self.order_parameter_mean
        );
        s += &format!("tempo error: {:+.4} %\n", self.tempo_error_percent);
        if let Some(r) = self.contraction_rate_per_s {
            s += &format!("contraction rate: {r:.3} /s\n");
        }
        if let Some(l) = self.leader_lag_ms {
            s += &format!("behind the leader: {l:.3} ms\n");
        }
        for e in &self.events {
            s += &format!(
                "event at {:.2} s: {}{} — {}\n",
                e.t_s,
                e.kind,
                e.robot.as_ref().map(|r| format!(" {r}")).unwrap_or_default(),
                e.recovery_s
                    .map_or("not recovered before the next event".to_string(), |r| format!(
                        "recovered in {r:.3} s"
                    ))
            );
        }
        s += &format!(
            "messages: {} sent, {} delivered, {} dropped\n",
            self.messages.sent, self.messages.delivered, self.messages.dropped
        );
        s
    }
}
