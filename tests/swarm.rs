//! The swarm simulator against theory, and its determinism.

use chorus::swarm::{simulate, Event, SwarmConfig};

fn base() -> SwarmConfig {
    SwarmConfig {
        robots: 8,
        duration_s: 20.0,
        ..SwarmConfig::default()
    }
}

#[test]
fn same_seed_same_report_other_seed_other_run() {
    let c = SwarmConfig {
        latency_s: 0.05,
        jitter_s: 0.02,
        loss: 0.05,
        clock_offset_s: 0.005,
        ..base()
    };
    let (a, sa) = simulate(&c).expect("runs");
    let (b, sb) = simulate(&c).expect("runs");
    assert_eq!(a, b);
    assert_eq!(sa, sb);
    let (other, _) = simulate(&SwarmConfig { seed: 2, ..c }).expect("runs");
    assert_ne!(a.messages, other.messages);
}

/// The spread of 8 robots shrinks at least at the contraction rate
/// ω(Nκ − 1) while it is large, and the group converges within the bound
/// plus the network's loop delay.
#[test]
fn convergence_obeys_the_contraction_rate() {
    let c = base();
    let omega = std::f64::consts::TAU / c.period_s;
    let (report, series) = simulate(&c).expect("runs");
    let at = |t: f64| series.iter().find(|p| p.t >= t).expect("sampled");
    let (a, b) = (at(0.1), at(0.3));
    let rate = (a.max_ms.ln() - b.max_ms.ln()) / (b.t - a.t);
    let bound = omega * (8.0 - 1.0);
    assert!(
        rate >= 0.8 * bound,
        "measured rate {rate:.2}/s, theory at least {bound:.2}/s (minus delay)"
    );
    let converged = report.convergence_s.expect("converges");
    let theory = (a.max_ms / 10.0).ln() / bound + a.t;
    assert!(
        converged <= theory + 0.2,
        "converged at {converged} s, theory {theory:.3} s"
    );
    assert!(report.steady_spread_max_ms < 0.1);
    assert!(report.tempo_error_percent.abs() < 0.1, "{}", report.tempo_error_percent);
}

/// During an outage every robot runs at its nominal speed: the group keeps
/// its tempo and its synchrony; after a fall the robot is back within
/// epsilon a little over the paper's one-second initialization.
#[test]
fn outage_keeps_nominal_speed_and_a_fall_recovers() {
    let c = SwarmConfig {
        duration_s: 40.0,
        events: vec![
            Event::Outage { from: 20.0, to: 35.0 },
            Event::Fall {
                robot: "r3".into(),
                t: 10.0,
            },
        ],
        ..base()
    };
    let (report, series) = simulate(&c).expect("runs");
    let omega = std::f64::consts::TAU / c.period_s;
    let during: Vec<_> = series.iter().filter(|p| p.t > 20.5 && p.t < 34.5).collect();
    let mut turned = 0.0;
    for w in during.windows(2) {
        turned += chorus::sync::wrap_angle(w[1].mean_phase - w[0].mean_phase);
    }
    let speed = turned / (during[during.len() - 1].t - during[0].t);
    assert!(
        (speed / omega - 1.0).abs() < 1e-3,
        "speed during the outage {speed} vs ω {omega}"
    );
    assert!(
        during.iter().all(|p| p.max_ms < 1.0),
        "synchrony kept during the outage"
    );
    let fall = report.events.iter().find(|e| e.kind == "fall").expect("fall reported");
    let rec = fall.recovery_s.expect("recovers");
    assert!((1.0..2.0).contains(&rec), "fall recovery {rec} s");
}

/// Without coupling ("NTP start"), a clock-rate error never recovers: the
/// spread grows with time; the quorum method holds it under epsilon.
#[test]
fn ntp_start_drifts_the_quorum_does_not() {
    let drift = SwarmConfig {
        uncoupled: true,
        clock_rate_error: 0.005,
        duration_s: 60.0,
        ..base()
    };
    let (r, _) = simulate(&drift).expect("runs");
    assert!(r.convergence_s.is_none());
    assert!(r.steady_spread_max_ms > 100.0, "{}", r.steady_spread_max_ms);
    let (q, _) = simulate(&SwarmConfig {
        uncoupled: false,
        ..drift
    })
    .expect("runs");
    assert!(q.steady_spread_max_ms < 10.0, "{}", q.steady_spread_max_ms);
}

#[test]
fn bad_scenarios_are_refused_with_a_reason() {
    assert!(Event::parse("fall", "r1").is_err());
    assert!(Event::parse("outage", "5..2")
        .expect_err("refused")
        .contains("after the start"));
    assert!(Event::parse("kappa-at", "3=x").is_err());
    let c = SwarmConfig {
        events: vec![Event::Fall {
            robot: "nobody".into(),
            t: 1.0,
        }],
        ..base()
    };
    assert!(simulate(&c).expect_err("unknown robot").contains("nobody"));
    assert!(simulate(&SwarmConfig { loss: 1.5, ..base() }).is_err());
}
