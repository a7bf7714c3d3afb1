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
    // The simulator stands it up after exactly the paper's 1 s; the group
    // is within epsilon at the next sample.
    assert!((1.0..1.015).contains(&rec), "fall recovery {rec} s");
    // The fallen robot's hello takes its old state out of the mean, so the
    // others are not dragged while it gets up, and it comes back where they
    // are: the first sample with it is within a millisecond.
    let back = series.iter().find(|p| p.t >= 10.0 && p.members == 8).expect("back");
    assert!(back.max_ms < 1.0, "back {:.3} ms off at {:.2} s", back.max_ms, back.t);
    let getting_up: Vec<_> = series.iter().filter(|p| p.t > 10.0 && p.t < back.t).collect();
    let mut turned = 0.0;
    for w in getting_up.windows(2) {
        turned += chorus::sync::wrap_angle(w[1].mean_phase - w[0].mean_phase);
    }
    let speed = turned / (getting_up[getting_up.len() - 1].t - getting_up[0].t);
    assert!(
        (speed / omega - 1.0).abs() < 1e-3,
        "the others' speed {speed} vs ω {omega}"
    );
}

/// A robot that goes quiet (its Wi-Fi dies) leaves the mean after the
/// server's silence window, long before its state is stale by timestamp, so
/// the group's tempo barely moves.
#[test]
fn a_quiet_robot_does_not_drag_the_group() {
    let c = SwarmConfig {
        duration_s: 20.0,
        stale_s: 5.0,
        events: vec![Event::Partition {
            robots: vec!["r5".into()],
            from: 10.0,
            to: 20.0,
        }],
        ..base()
    };
    let omega = std::f64::consts::TAU / c.period_s;
    let speed_over = |series: &[chorus::swarm::SeriesPoint]| {
        let w: Vec<_> = series.iter().filter(|p| p.t > 10.0 && p.t < 12.0).collect();
        let turned: f64 = w
            .windows(2)
            .map(|p| chorus::sync::wrap_angle(p[1].mean_phase - p[0].mean_phase))
            .sum();
        turned / (w[w.len() - 1].t - w[0].t) / omega - 1.0
    };
    let (_, quick) = simulate(&c).expect("runs");
    let (_, slow) = simulate(&SwarmConfig { silence_s: 5.0, ..c }).expect("runs");
    let (q, s) = (speed_over(&quick).abs(), speed_over(&slow).abs());
    assert!(q < 0.01, "tempo error with the silence window: {q}");
    assert!(s > 3.0 * q, "without it the quiet robot drags more: {s} vs {q}");
}

/// The baseline the paper replaced cannot absorb a late start: a robot
/// that starts 300 ms late stays 300 ms late; under the quorum it joins the
/// group through the initialization.
#[test]
fn a_late_start_stays_late_under_ntp_and_joins_under_the_quorum() {
    let c = SwarmConfig {
        robots: 7,
        scatter_rad: 0.0,
        duration_s: 10.0,
        events: vec![Event::Join {
            robot: "r8".into(),
            t: 0.3,
        }],
        ..base()
    };
    let (ntp, _) = simulate(&SwarmConfig {
        uncoupled: true,
        ..c.clone()
    })
    .expect("runs");
    assert!(
        (ntp.steady_spread_max_ms - 300.0).abs() < 1.0,
        "NTP start: {} ms",
        ntp.steady_spread_max_ms
    );
    let (quorum, _) = simulate(&c).expect("runs");
    assert!(
        quorum.steady_spread_max_ms < 0.1,
        "quorum: {} ms",
        quorum.steady_spread_max_ms
    );
    let join = quorum.events.iter().find(|e| e.kind == "join").expect("reported");
    assert!(join.recovery_s.is_some_and(|r| r < 1.1), "{:?}", join.recovery_s);
}

/// Every scenario in scenarios/ parses and runs.
#[test]
fn every_shipped_scenario_runs() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).expect("scenarios/") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "ron") {
            let mut c = chorus::swarm::load_scenario(&path).unwrap_or_else(|e| panic!("{e}"));
            c.duration_s = c.duration_s.min(5.0);
            c.events
                .retain(|e| !matches!(e, Event::Outage { to, .. } | Event::Partition { to, .. } if *to > 5.0));
            simulate(&c).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            count += 1;
        }
    }
    assert!(count >= 3, "only {count} scenarios");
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

/// The point that caught the rotation prediction's radial straight line
/// (issue 14): 400 ± 200 ms one way with 5 % loss. The old rotation ran the
/// radius out along a line over the long delays and broke up (1 885 ms
/// widest gap, tempo −25 %); turned by the angular rate with a bounded
/// radius it converges to under 2 ms RMS, under 10 ms widest, and keeps
/// the tempo (measured: 0.35 ms RMS, 3.6 ms widest, −0.015 %, converged at
/// 8.0 s). The clocks agree here, as NTP would have them: this is the
/// prediction's test; estimating offsets over such a network costs spread
/// of its own (docs/results.md h).
#[test]
fn rotation_holds_400_ms_with_200_ms_jitter_and_loss() {
    let c = SwarmConfig {
        robots: 8,
        duration_s: 30.0,
        latency_s: 0.4,
        jitter_s: 0.2,
        loss: 0.05,
        seed: 3,
        prediction: chorus::sync::Prediction::Rotation,
        clock_sync: false,
        ..SwarmConfig::default()
    };
    let (report, _) = simulate(&c).expect("runs");
    eprintln!(
        "FIGURE 400±200 ms rotation: converged {:?} s, steady RMS {:.3} ms, widest {:.3} ms, tempo {:+.3} %",
        report.convergence_s, report.steady_spread_rms_ms, report.steady_spread_max_ms, report.tempo_error_percent
    );
    assert!(report.convergence_s.is_some(), "never converged");
    assert!(
        report.steady_spread_rms_ms < 2.0,
        "RMS {} ms",
        report.steady_spread_rms_ms
    );
    assert!(
        report.steady_spread_max_ms < 10.0,
        "widest {} ms",
        report.steady_spread_max_ms
    );
    assert!(
        report.tempo_error_percent.abs() < 0.5,
        "tempo {} %",
        report.tempo_error_percent
    );
}

/// Issue 14's goal: 1 000 ± 500 ms one way, 5 % loss, each stream in
/// order, clocks 2 s apart and 100 ppm off, estimated as the agent does
/// (datagram pings, the floor lines) with the gain held to π over the
/// round trip: synchronized, under 10 ms widest over the last half minute
/// (measured, seeds 1–3: 4.8, 3.8, 5.4 ms; with the stream's pings and
/// the paper's gain, 39–48 ms).
#[test]
fn a_second_each_way_with_clocks_seconds_apart_holds_under_10_ms() {
    let c = SwarmConfig {
        robots: 8,
        duration_s: 60.0,
        latency_s: 1.0,
        jitter_s: 0.5,
        loss: 0.05,
        clock_offset_s: 2.0,
        clock_drift_ppm: 100.0,
        seed: 2,
        prediction: chorus::sync::Prediction::Rotation,
        pings: chorus::sync::clock_offset::PingPath::Datagram,
        ..SwarmConfig::default()
    };
    let (report, _) = simulate(&c).expect("runs");
    eprintln!(
        "FIGURE 1000±500 ms, clocks ±2 s: converged {:?} s, steady RMS {:.3} ms, widest {:.3} ms, tempo {:+.4} %",
        report.convergence_s, report.steady_spread_rms_ms, report.steady_spread_max_ms, report.tempo_error_percent
    );
    assert!(report.convergence_s.is_some(), "never converged");
    assert!(
        report.steady_spread_max_ms < 10.0,
        "widest {} ms",
        report.steady_spread_max_ms
    );
    assert!(
        report.tempo_error_percent.abs() < 0.05,
        "tempo {} %",
        report.tempo_error_percent
    );
    // The same network with the stream's pings: the estimate is what holds it.
    let stream = SwarmConfig {
        pings: chorus::sync::clock_offset::PingPath::Stream,
        ..c
    };
    let (behind, _) = simulate(&stream).expect("runs");
    assert!(
        behind.steady_spread_max_ms > 1.5 * report.steady_spread_max_ms,
        "the stream's pings did as well: {} ms",
        behind.steady_spread_max_ms
    );
}

/// Clocks 2 s apart and 100 ppm off, with no NTP: the robots measure their
/// offsets with ping/pong and stamp the server's time, so the group holds
/// the spread of the run whose clocks start together (within 10 %), on a
/// quiet network and on a Wi-Fi's 50 ± 25 ms. Without the estimate the same
/// clocks tear the group apart. (Against clocks that agree and need no
/// estimate at all, the estimate itself costs spread on a jittery network:
/// printed, and in docs/results.md h.)
#[test]
fn clocks_seconds_apart_keep_the_spread_of_true_clocks() {
    for (latency_s, jitter_s) in [(0.0, 0.0), (0.05, 0.025)] {
        // 40 s: the steady half begins after the drift is fitted (10 s of
        // samples), which corrects the offset by a tenth of a millisecond.
        let c = SwarmConfig {
            latency_s,
            jitter_s,
            seed: 3,
            duration_s: 40.0,
            prediction: chorus::sync::Prediction::Rotation,
            ..base()
        };
        let run = |c: SwarmConfig| simulate(&c).expect("runs").0;
        let together = run(c.clone());
        let agreeing = run(SwarmConfig {
            clock_sync: false,
            ..c.clone()
        });
        let apart = SwarmConfig {
            clock_offset_s: 2.0,
            clock_drift_ppm: 100.0,
            ..c.clone()
        };
        let synced = run(apart.clone());
        let unsynced = run(SwarmConfig {
            clock_sync: false,
            ..apart
        });
        eprintln!(
            "FIGURE clocks ±2 s, ±100 ppm at {:.0} ± {:.0} ms: RMS {:.4} ms (clocks together {:.4} ms, \
             agreeing with no estimate {:.4} ms, apart with no estimate {:.1} ms); tempo {:+.4} %",
            latency_s * 1e3,
            jitter_s * 1e3,
            synced.steady_spread_rms_ms,
            together.steady_spread_rms_ms,
            agreeing.steady_spread_rms_ms,
            unsynced.steady_spread_rms_ms,
            synced.tempo_error_percent
        );
        // Both spreads are the estimate's own error on the same network, drawn
        // differently: clocks apart may not cost more than 10 % (being
        // luckier is no defect).
        let allowed = 0.1 * together.steady_spread_rms_ms + 0.001;
        assert!(
            synced.steady_spread_rms_ms - together.steady_spread_rms_ms <= allowed,
            "{latency_s} s: {} ms against {} ms with clocks together",
            synced.steady_spread_rms_ms,
            together.steady_spread_rms_ms
        );
        assert!(
            synced.tempo_error_percent.abs() < 0.05,
            "tempo {} %",
            synced.tempo_error_percent
        );
        assert!(
            unsynced.steady_spread_rms_ms > 100.0,
            "{} ms",
            unsynced.steady_spread_rms_ms
        );
    }
}

/// "Converged" needs the gap held under epsilon for the hold, not one good
/// final sample: a run that only just gets under it is "not converged",
/// and the text says over which stretch it looked.
#[test]
fn convergence_is_held_not_one_good_sample() {
    // 8 robots scattered over 3 rad close the gap in about 0.2 s (κ = 1).
    let run = |duration_s: f64, hold_s: f64| {
        simulate(&SwarmConfig {
            duration_s,
            hold_s,
            ..base()
        })
        .expect("runs")
        .0
    };
    let settled = run(5.0, 1.0).convergence_s.expect("converged in 5 s");
    assert!(settled > 0.05 && settled < 1.0, "{settled}");
    // The same run, cut to end just after it gets under epsilon.
    let short = run(settled + 0.3, 1.0);
    assert_eq!(short.convergence_s, None, "granted on {:.2} s of good samples", 0.3);
    assert!(short.text().contains("not converged over the run"), "{}", short.text());
    assert_eq!(run(settled + 0.3, 0.2).convergence_s, Some(settled));
    // With an event, the figure is for the stretch before it, and says so.
    let c = SwarmConfig {
        events: vec![Event::Fall {
            robot: "r1".into(),
            t: 3.0,
        }],
        ..base()
    };
    let text = simulate(&c).expect("runs").0.text();
    assert!(text.contains("converged before the first event at 3.00 s"), "{text}");
}

/// `chorus sweep` refuses the options it would drop, and a scenario's
/// switch can be turned off from the command line.
#[test]
fn the_lab_s_command_line_drops_nothing_silently() {
    let chorus = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_chorus"))
            .args(args)
            .output()
            .expect("chorus")
    };
    for (option, value, by) in [
        ("--latency", "100", "--latencies"),
        ("--jitter", "100", "--jitter-ratio"),
        ("--prediction", "rotation", "--predictions"),
    ] {
        let out = chorus(&["sweep", option, value, "--duration", "1"]);
        assert!(!out.status.success());
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(e.contains(&format!("give {by} instead")), "{e}");
    }
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/music-leader.ron");
    let with = chorus(&["swarm", "--scenario", scenario, "--duration", "2", "--json"]);
    let without = chorus(&[
        "swarm",
        "--scenario",
        scenario,
        "--duration",
        "2",
        "--json",
        "--leader=false",
    ]);
    let lag = |o: &std::process::Output| {
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
        v["leader_lag_ms"].is_number()
    };
    assert!(lag(&with), "the scenario has a leader");
    assert!(!lag(&without), "--leader=false left the leader in");
    // A scenario's NTP start (no coupling: nothing sent) undone by
    // `--ntp-start=false`.
    let scratch = super::scratch::Scratch::new("ntp");
    let ntp = scratch.join("ntp.ron");
    std::fs::write(&ntp, "(robots: 4, duration_s: 2.0, uncoupled: true)").expect("scenario");
    let ntp = ntp.to_string_lossy().to_string();
    let sent = |o: &std::process::Output| {
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
        v["messages"]["sent"].as_u64().expect("sent")
    };
    let uncoupled = chorus(&["swarm", "--scenario", &ntp, "--json"]);
    let coupled = chorus(&["swarm", "--scenario", &ntp, "--json", "--ntp-start=false"]);
    assert_eq!(sent(&uncoupled), 0, "an NTP start sends nothing");
    assert!(sent(&coupled) > 0, "--ntp-start=false left the NTP start in");
}

/// After an outage each robot reconnects on the real agent's schedule (0.1 s
/// doubling to 2 s from the loss): a 10 s outage from 15 s has its tries at
/// 15.1, 15.3, 15.7, 16.5, 18.1, 20.1, 22.1, 24.1 and 26.1 s, so the group,
/// drifted apart by ±0.5 % timers, is back 1.1 s after the server plus the
/// contraction, not at once.
#[test]
fn after_an_outage_robots_reconnect_with_the_agent_s_backoff() {
    let c = SwarmConfig {
        duration_s: 32.0,
        clock_rate_error: 0.005,
        events: vec![Event::Outage { from: 15.0, to: 25.0 }],
        ..base()
    };
    let (report, series) = simulate(&c).expect("runs");
    let rec = report.events[0].recovery_s.expect("recovers");
    assert!((1.1..1.3).contains(&rec), "recovered {rec:.3} s after the server");
    // Until the first try after the server is back, no robot is pulled:
    // the gap it grew during the outage is still there.
    let window = |from: f64, to: f64| series.iter().filter(move |p| p.t >= from && p.t < to);
    let narrowest = window(25.0, 26.09).map(|p| p.max_ms).fold(f64::INFINITY, f64::min);
    assert!(narrowest > 50.0, "pulled before reconnecting: {narrowest:.1} ms");
    let widest = window(26.5, 32.0).map(|p| p.max_ms).fold(0.0, f64::max);
    assert!(widest < 10.0, "{widest:.1} ms after reconnecting");
}
