//! `chorus swarm` and `chorus sweep`: the swarm lab's command line.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};
use clap::Args;

use chorus::plot::{self, Line, Mark, Panel};
use chorus::swarm::{load_scenario, simulate, write_series_csv, Event, Report, SeriesPoint, SwarmConfig};
use chorus::sync::{Integrator, Prediction};

/// Every option is optional: what is not given comes from `--scenario`, or
/// else from the defaults (shown in `--help`).
#[derive(Args, Debug, Clone)]
pub struct SwarmArgs {
    /// A scenario file (RON, see scenarios/); options given here override it.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Number of robots (named r1, r2, ...) [default: 8].
    #[arg(long)]
    robots: Option<usize>,
    /// Oscillator period T in seconds [default: 2].
    #[arg(long)]
    period: Option<f64>,
    /// Coupling strength κ [default: 1].
    #[arg(long)]
    kappa: Option<f64>,
    /// Simulated seconds [default: 30].
    #[arg(long)]
    duration: Option<f64>,
    /// Oscillator loop step, ms [default: 10].
    #[arg(long)]
    step: Option<f64>,
    /// States sent per second by each robot [default: 50].
    #[arg(long)]
    send_rate: Option<f64>,
    /// Server broadcasts per second [default: 50].
    #[arg(long)]
    rate: Option<f64>,
    /// Staleness limit, s, plus twice the round trip each robot measures (none with --no-clock-sync) [default: 1].
    #[arg(long)]
    stale: Option<f64>,
    /// The server leaves out a robot not heard from for this long, s, plus half its round trip [default: 0.25].
    #[arg(long)]
    silence: Option<f64>,
    /// One-way latency per message, ms [default: 0].
    #[arg(long)]
    latency: Option<f64>,
    /// Jitter: latency ± this, uniform, ms [default: 0].
    #[arg(long)]
    jitter: Option<f64>,
    /// Probability that a message is lost [default: 0].
    #[arg(long)]
    loss: Option<f64>,
    /// Each robot's clock is off by up to ± this, ms [default: 0].
    #[arg(long)]
    clock_offset: Option<f64>,
    /// Each robot's oscillator runs fast or slow by up to ± this, % (its timer is off; NTP keeps timestamps right).
    #[arg(long)]
    clock_rate_error: Option<f64>,
    /// Each robot's clock runs fast or slow by up to ± this, ppm [default: 0].
    #[arg(long)]
    clock_drift_ppm: Option<f64>,
    /// Robots neither ping nor use an offset estimate: they stamp their own clocks (the paper, on NTP), and the limits stay at --stale and --silence.
    #[arg(long)]
    no_clock_sync: bool,
    /// How pings and pongs travel: stream (on each robot's connection, in
    /// order) or datagram (beside it, as UDP) [default: stream].
    #[arg(long)]
    pings: Option<chorus::sync::clock_offset::PingPath>,
    /// Add a music leader at fixed speed (`--leader=false` takes a
    /// scenario's away).
    #[arg(long, num_args = 0..=1, require_equals = true, default_missing_value = "true", value_name = "BOOL")]
    leader: Option<bool>,
    /// none, linear (the paper) or rotation [default: linear].
    #[arg(long)]
    prediction: Option<Prediction>,
    /// The server averages every fresh state alike, as the paper does,
    /// instead of leaving out those far from the rest (`=false`: the robust
    /// mean, whatever the scenario says).
    #[arg(long, num_args = 0..=1, require_equals = true, default_missing_value = "true", value_name = "BOOL")]
    paper_mean: Option<bool>,
    /// euler (the paper) or stable [default: stable].
    #[arg(long)]
    integrator: Option<Integrator>,
    /// The baseline the paper replaced: all start at phase 0 at time 0, no
    /// coupling (`--ntp-start=false` undoes a scenario's).
    #[arg(long, num_args = 0..=1, require_equals = true, default_missing_value = "true", value_name = "BOOL")]
    ntp_start: Option<bool>,
    /// Initial phases scattered over this many radians [default: 3].
    #[arg(long)]
    scatter: Option<f64>,
    /// Random seed [default: 1].
    #[arg(long)]
    seed: Option<u64>,
    /// Converged when the widest gap stays under this, ms [default: 10]…
    #[arg(long)]
    epsilon_ms: Option<f64>,
    /// …for at least this long, s [default: 1].
    #[arg(long)]
    hold: Option<f64>,
    /// NAME@T: the robot falls (reset to a random phase, rejoins).
    #[arg(long)]
    fall: Vec<String>,
    /// NAME@T: the robot leaves.
    #[arg(long)]
    leave: Vec<String>,
    /// NAME@T: the robot joins (a new name adds a robot).
    #[arg(long)]
    join: Vec<String>,
    /// T1..T2: the server is gone.
    #[arg(long)]
    outage: Vec<String>,
    /// T=K: the operator sets κ.
    #[arg(long)]
    kappa_at: Vec<String>,
    /// NAMES@T1..T2: these robots (comma-separated) are cut off.
    #[arg(long)]
    partition: Vec<String>,
    /// Print the report as JSON (see docs/swarm.md).
    #[arg(long)]
    json: bool,
    /// Write the time series (every 10 ms) as CSV.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Draw the spread over time, with the events marked, as PNG.
    #[arg(long, value_name = "FILE.png")]
    plot: Option<PathBuf>,
}

impl SwarmArgs {
    /// The scenario: the file (or the defaults), then the options over it.
    fn config(&self) -> anyhow::Result<SwarmConfig> {
        let mut c = match &self.scenario {
            Some(p) => load_scenario(p)?,
            None => SwarmConfig::default(),
        };
        let ms = |v: f64| v / 1000.0;
        macro_rules! set {
            ($field:ident, $opt:expr) => {
                if let Some(v) = $opt {
                    c.$field = v;
                }
            };
        }
        set!(robots, self.robots);
        set!(period_s, self.period);
        set!(kappa, self.kappa);
        set!(duration_s, self.duration);
        set!(step_s, self.step.map(ms));
        set!(send_rate_hz, self.send_rate);
        set!(rate_hz, self.rate);
        set!(stale_s, self.stale);
        set!(silence_s, self.silence);
        set!(latency_s, self.latency.map(ms));
        set!(jitter_s, self.jitter.map(ms));
        set!(loss, self.loss);
        set!(clock_offset_s, self.clock_offset.map(ms));
        set!(clock_rate_error, self.clock_rate_error.map(|p| p / 100.0));
        set!(clock_drift_ppm, self.clock_drift_ppm);
        if self.no_clock_sync {
            c.clock_sync = false;
        }
        set!(prediction, self.prediction);
        set!(pings, self.pings);
        if let Some(paper) = self.paper_mean {
            c.mean_rule = if paper {
                chorus::sync::MeanRule::Paper
            } else {
                chorus::sync::MeanRule::Robust
            };
        }
        set!(integrator, self.integrator);
        set!(scatter_rad, self.scatter);
        set!(seed, self.seed);
        set!(epsilon_ms, self.epsilon_ms);
        set!(hold_s, self.hold);
        set!(leader, self.leader);
        set!(uncoupled, self.ntp_start);
        for (kind, list) in [
            ("fall", &self.fall),
            ("leave", &self.leave),
            ("join", &self.join),
            ("outage", &self.outage),
            ("kappa-at", &self.kappa_at),
            ("partition", &self.partition),
        ] {
            for text in list {
                c.events.push(Event::parse(kind, text).map_err(anyhow::Error::msg)?);
            }
        }
        Ok(c)
    }
}

pub fn swarm(a: SwarmArgs) -> anyhow::Result<()> {
    let config = a.config()?;
    let (report, series) = simulate(&config).map_err(anyhow::Error::msg)?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        out!("{}", report.text());
        let omega = std::f64::consts::TAU / config.period_s;
        let n = report.robots as f64;
        outln!(
            "theory: contraction at least ω(Nκ − 1) = {:.3} /s, near the cycle ωNκ = {:.3} /s",
            omega * (n * config.kappa - 1.0),
            omega * n * config.kappa
        );
    }
    if let Some(path) = &a.csv {
        write_series_csv(path, &series).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &a.plot {
        plot_run(path, &config, &report, &series)?;
    }
    Ok(())
}

fn describe(config: &SwarmConfig) -> String {
    let mut s = format!(
        "{} robots, T = {} s, κ = {}, latency {} ± {} ms, loss {} %, {} prediction",
        config.robots,
        config.period_s,
        config.kappa,
        config.latency_s * 1000.0,
        config.jitter_s * 1000.0,
        config.loss * 100.0,
        config.prediction
    );
    if config.uncoupled {
        s += ", NTP start (no coupling)";
    }
    s
}

fn plot_run(path: &Path, config: &SwarmConfig, report: &Report, series: &[SeriesPoint]) -> anyhow::Result<()> {
    let marks = config
        .events
        .iter()
        .map(|e| {
            let (from, to) = match e {
                Event::Outage { from, to } | Event::Partition { from, to, .. } => (*from, *to),
                Event::Fall { t, .. } | Event::Leave { t, .. } | Event::Join { t, .. } | Event::KappaAt { t, .. } => {
                    (*t, *t)
                }
            };
            let label = match e {
                Event::KappaAt { kappa, .. } => format!("κ = {kappa}"),
                _ => match e.robot() {
                    Some(r) => format!("{} {r}", e.kind()),
                    None => e.kind().to_string(),
                },
            };
            Mark { from, to, label }
        })
        .collect();
    let mut lines = vec![
        Line {
            label: "widest gap".into(),
            points: series.iter().map(|p| (p.t, p.max_ms)).collect(),
        },
        Line {
            label: "RMS deviation".into(),
            points: series.iter().map(|p| (p.t, p.rms_ms)).collect(),
        },
    ];
    if config.leader {
        let omega = std::f64::consts::TAU / config.period_s;
        lines.push(Line {
            label: "behind the leader".into(),
            points: series
                .iter()
                .filter_map(|p| {
                    p.leader_phase
                        .map(|l| (p.t, chorus::sync::wrap_angle(l - p.mean_phase).abs() / omega * 1000.0))
                })
                .collect(),
        });
    }
    let panel = Panel {
        title: format!("Phase spread: {}", describe(config)),
        x_label: "time (s)".into(),
        y_label: "spread (ms)".into(),
        log_y: true,
        lines,
        marks,
        threshold: Some((report.epsilon_ms, format!("ε = {} ms", report.epsilon_ms))),
    };
    plot::draw(path, 1200, 500, &[panel])?;
    Ok(())
}

/// `chorus sweep`: the same scenario over a range of latencies.
#[derive(Args, Debug)]
pub struct SweepArgs {
    #[command(flatten)]
    swarm: SwarmArgs,
    /// Latencies to run, ms: FROM..TO/STEP (e.g. 0..2000/100) or a comma list.
    #[arg(long, default_value = "0..2000/100")]
    latencies: String,
    /// Jitter as a fraction of each latency.
    #[arg(long, default_value_t = 0.5)]
    jitter_ratio: f64,
    /// Predictions to compare (comma-separated).
    #[arg(long, default_value = "none,linear,rotation", value_delimiter = ',')]
    predictions: Vec<Prediction>,
}

/// One run of a sweep.
#[derive(Debug, serde::Serialize)]
struct SweepRow {
    prediction: String,
    latency_ms: f64,
    jitter_ms: f64,
    steady_spread_rms_ms: f64,
    steady_spread_max_ms: f64,
    tempo_error_percent: f64,
    convergence_s: Option<f64>,
}

fn parse_latencies(s: &str) -> anyhow::Result<Vec<f64>> {
    let bad = || anyhow::anyhow!("--latencies {s}: expected FROM..TO/STEP or a comma-separated list of ms");
    let values: Vec<f64> = if let Some((range, step)) = s.split_once('/') {
        let (a, b) = range.split_once("..").ok_or_else(bad)?;
        let (a, b, step): (f64, f64, f64) = (
            a.trim().parse().map_err(|_| bad())?,
            b.trim().parse().map_err(|_| bad())?,
            step.trim().parse().map_err(|_| bad())?,
        );
        if !(step > 0.0 && b >= a && (b - a) / step <= 10_000.0) {
            return Err(bad());
        }
        let n = ((b - a) / step + 1e-9).floor() as usize;
        (0..=n).map(|i| a + i as f64 * step).collect()
    } else {
        s.split(',')
            .map(|v| v.trim().parse().map_err(|_| bad()))
            .collect::<Result<_, _>>()?
    };
    if values.is_empty() || values.iter().any(|v| !(0.0..=60_000.0).contains(v)) {
        return Err(anyhow::anyhow!(
            "--latencies {s}: every latency must be a number from 0 to 60000 ms"
        ));
    }
    Ok(values)
}

pub fn sweep(a: SweepArgs) -> anyhow::Result<()> {
    // The sweep sets these per run: a value given would be dropped.
    for (given, option, by) in [
        (a.swarm.latency.is_some(), "--latency", "--latencies"),
        (a.swarm.jitter.is_some(), "--jitter", "--jitter-ratio"),
        (a.swarm.prediction.is_some(), "--prediction", "--predictions"),
    ] {
        if given {
            bail!("a sweep sets {option} for each run: give {by} instead");
        }
    }
    let base = a.swarm.config()?;
    let latencies = parse_latencies(&a.latencies)?;
    chorus::bounds::check("--jitter-ratio", a.jitter_ratio, 0.0..=10.0, "")?;
    let mut rows = Vec::new();
    for &prediction in &a.predictions {
        for &latency in &latencies {
            let mut c = base.clone();
            c.prediction = prediction;
            c.latency_s = latency / 1000.0;
            c.jitter_s = latency * a.jitter_ratio / 1000.0;
            let (r, _) = simulate(&c).map_err(anyhow::Error::msg)?;
            rows.push(SweepRow {
                prediction: prediction.to_string(),
                latency_ms: latency,
                jitter_ms: latency * a.jitter_ratio,
                steady_spread_rms_ms: r.steady_spread_rms_ms,
                steady_spread_max_ms: r.steady_spread_max_ms,
                tempo_error_percent: r.tempo_error_percent,
                convergence_s: r.convergence_s,
            });
        }
    }
    if a.swarm.json {
        outln!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        outln!(
            "{:>10} {:>11} {:>10} {:>14} {:>13} {:>12} {:>12}",
            "prediction",
            "latency ms",
            "jitter ms",
            "spread rms ms",
            "spread max ms",
            "tempo err %",
            "converged s"
        );
        for r in &rows {
            outln!(
                "{:>10} {:>11} {:>10} {:>14.3} {:>13.3} {:>+12.4} {:>12}",
                r.prediction,
                r.latency_ms,
                r.jitter_ms,
                r.steady_spread_rms_ms,
                r.steady_spread_max_ms,
                r.tempo_error_percent,
                r.convergence_s.map_or("not converged".into(), |c| format!("{c:.2}"))
            );
        }
    }
    if let Some(path) = &a.swarm.csv {
        let mut s = String::from(
            "prediction,latency_ms,jitter_ms,steady_spread_rms_ms,steady_spread_max_ms,tempo_error_percent,convergence_s\n",
        );
        for r in &rows {
            s += &format!(
                "{},{},{},{},{},{},{}\n",
                r.prediction,
                r.latency_ms,
                r.jitter_ms,
                r.steady_spread_rms_ms,
                r.steady_spread_max_ms,
                r.tempo_error_percent,
                r.convergence_s.map(|c| c.to_string()).unwrap_or_default()
            );
        }
        chorus::fsutil::write_atomic(path, s.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &a.swarm.plot {
        let per = |f: &dyn Fn(&SweepRow) -> f64| -> Vec<Line> {
            a.predictions
                .iter()
                .map(|p| Line {
                    label: p.to_string(),
                    points: rows
                        .iter()
                        .filter(|r| r.prediction == p.to_string())
                        .map(|r| (r.latency_ms, f(r)))
                        .collect(),
                })
                .collect()
        };
        let mut c = base.clone();
        c.latency_s = 0.0;
        let what = format!(
            "{} robots, T = {} s, κ = {}, jitter = {} × latency, loss {} %",
            c.robots,
            c.period_s,
            c.kappa,
            a.jitter_ratio,
            c.loss * 100.0
        );
        let panels = [
            Panel {
                title: format!("Steady spread (RMS, last half): {what}"),
                x_label: "one-way latency (ms)".into(),
                y_label: "spread (ms)".into(),
                log_y: true,
                lines: per(&|r| r.steady_spread_rms_ms),
                marks: vec![],
                threshold: Some((base.epsilon_ms, format!("ε = {} ms", base.epsilon_ms))),
            },
            Panel {
                title: "Tempo error of the group (last half)".into(),
                x_label: "one-way latency (ms)".into(),
                y_label: "|tempo error| (%)".into(),
                log_y: true,
                lines: per(&|r| r.tempo_error_percent.abs()),
                marks: vec![],
                threshold: None,
            },
        ];
        plot::draw(path, 1200, 800, &panels)?;
    }
    Ok(())
}
