//! The sync core against the theory of the paper.

use std::f64::consts::PI;

use chorus::protocol::MeanMsg;
use chorus::robot::AgentCore;
use chorus::sync::{phase_spread, wrap_angle, Integrator, Oscillator, Vec2};

/// Steps every oscillator once against the exact, instantaneous group mean
/// (the all-to-all system the paper analyses).
fn step_all(oscs: &mut [Oscillator], integrator: Integrator, dt: f64, kappa: f64) {
    let n = oscs.len() as f64;
    let mean = oscs.iter().fold(Vec2::default(), |acc, o| acc + o.state) * (1.0 / n);
    let gain = n * oscs[0].omega * kappa;
    for o in oscs.iter_mut() {
        o.step(integrator, dt, Some((mean, gain)));
    }
}

/// The paper's figure: N = 3, κ = 1, ω = 1, x_i(0) = −1 + i/10,
/// y_i(0) = 2 + i/10. The distance |X₁ − X₃| must stay under the contraction
/// bound d₀·e^{−ω(Nκ−1)t} at all times, and near the limit cycle decay at the
/// rate ω·Nκ.
#[test]
fn papers_figure_obeys_the_contraction_bound() {
    for integrator in [Integrator::Euler, Integrator::Stable] {
        let (n, kappa, omega) = (3usize, 1.0, 1.0);
        let mut oscs: Vec<Oscillator> = (1..=n)
            .map(|i| Oscillator {
                omega,
                state: Vec2::new(-1.0 + i as f64 / 10.0, 2.0 + i as f64 / 10.0),
            })
            .collect();
        let dt = 1e-4;
        let d0 = oscs[0].state.distance(oscs[2].state);
        let beta = omega * (n as f64 * kappa - 1.0);
        let near_cycle_rate = omega * n as f64 * kappa;
        let mut log = Vec::new();
        let mut t = 0.0;
        while t < 6.0 {
            step_all(&mut oscs, integrator, dt, kappa);
            t += dt;
            let d = oscs[0].state.distance(oscs[2].state);
            let bound = d0 * (-beta * t).exp();
            assert!(
                d <= bound * (1.0 + 1e-6),
                "{integrator:?}: at t = {t:.3}, distance {d:e} exceeds the bound {bound:e}"
            );
            log.push((t, d));
        }
        // Measured rate between t = 3 and t = 5, once on the limit cycle.
        let at = |tt: f64| log.iter().find(|(t, _)| *t >= tt).map(|(_, d)| *d).expect("sampled");
        let rate = (at(3.0).ln() - at(5.0).ln()) / 2.0;
        assert!(
            (rate - near_cycle_rate).abs() < 0.02 * near_cycle_rate,
            "{integrator:?}: measured contraction rate {rate:.4}, theory ω·Nκ = {near_cycle_rate}"
        );
        // And at least the global rate ω(Nκ − 1) over the whole run.
        let overall = (d0.ln() - at(5.0).ln()) / 5.0;
        assert!(
            overall >= beta,
            "{integrator:?}: overall rate {overall} below ω(Nκ−1) = {beta}"
        );
    }
}

fn scattered(n: usize, period_s: f64) -> Vec<Oscillator> {
    // A deterministic scatter of phases over 2.5 rad.
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    (0..n)
        .map(|_| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            Oscillator::with_period(period_s, (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.5)
        })
        .collect()
}

/// N = 1000, κ = 1, T = 2 s, dt = 20 ms: the gain N·ω·κ·dt is 62.8, far past
/// explicit Euler's limit of 2. The stable step converges; Euler diverges.
#[test]
fn stiff_swarm_stable_step_converges_and_euler_diverges() {
    let (n, period, dt, kappa) = (1000, 2.0, 0.02, 1.0);
    let omega = 2.0 * PI / period;
    assert!(n as f64 * omega * kappa * dt > 2.0);

    let mut stable = scattered(n, period);
    let mut phases_at_1s = 0.0;
    for k in 1..=100 {
        step_all(&mut stable, Integrator::Stable, dt, kappa);
        if k == 50 {
            phases_at_1s = stable[0].phase();
        }
    }
    let phases: Vec<f64> = stable.iter().map(|o| o.phase()).collect();
    let s = phase_spread(&phases, omega);
    assert!(s.max_ms < 1e-6, "stable step spread after 2 s: {} ms", s.max_ms);
    assert!(
        stable.iter().all(|o| (o.state.norm() - 1.0).abs() < 1e-3),
        "back on the limit cycle"
    );
    // The group runs at ω: one second is half a turn.
    assert!((wrap_angle(stable[0].phase() - phases_at_1s) - PI).abs() < 1e-6);

    let mut euler = scattered(n, period);
    let mut diverged_at = None;
    for k in 1..=100 {
        step_all(&mut euler, Integrator::Euler, dt, kappa);
        if euler.iter().any(|o| !o.is_healthy()) {
            diverged_at = Some(k);
            break;
        }
    }
    let k = diverged_at.expect("explicit Euler must diverge at N·ω·κ·dt = 62.8");
    assert!(k <= 10, "diverged only after {k} steps");
}

/// Whatever the inputs — NaN and infinite times, means, N and κ, clocks that
/// jump back, an Euler step far past its stability limit — the phase that
/// reaches a joint command is finite; a broken state is re-initialized.
#[test]
fn state_and_command_stay_finite_for_any_input() {
    let mut rng = Rng(12345);
    for integrator in [Integrator::Euler, Integrator::Stable] {
        let mut core = AgentCore::new(2.0, 0.3, 1000.0);
        core.integrator = integrator;
        let mut t = 1000.0;
        let mut reinit = 0;
        for _ in 0..20_000 {
            let dt = if rng.next() % 10 == 0 { rng.pick(1.0) } else { 0.01 };
            t += if dt.is_finite() { dt } else { 0.0 };
            let now = if rng.next() % 50 == 0 { dt } else { t };
            let answer = (rng.next() % 3 != 0).then(|| MeanMsg {
                time: if rng.next() % 5 == 0 { rng.pick(1e3) } else { t - 0.01 },
                mx: rng.pick(2.0),
                dmx: rng.pick(5.0),
                my: rng.pick(2.0),
                dmy: rng.pick(5.0),
                n: [0, 1, 4, 1000, u32::MAX][rng.next() as usize % 5],
                kappa: rng.pick(1e3).abs(),
            });
            let out = core.step(now, answer.as_ref());
            assert!(out.phase.is_finite(), "phase {out:?}");
            assert!(out.state.x.is_finite() && out.state.y.is_finite(), "state {out:?}");
            assert!(
                out.state.dx.is_finite() && out.state.dy.is_finite(),
                "derivative {out:?}"
            );
            reinit += u64::from(out.reinitialized);
        }
        if integrator == Integrator::Euler {
            assert!(reinit > 0, "the Euler run was meant to blow up and be re-initialized");
        }
        assert_eq!(reinit, core.reinitializations());
    }
}

/// A small deterministic generator that also yields the awkward values.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 33
    }

    /// A number in ±scale, or one time in four NaN, ±∞, ±0, ±1e308 or 1e-300.
    fn pick(&mut self, scale: f64) -> f64 {
        const SPECIALS: [f64; 10] = [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.0,
            -0.0,
            1e308,
            -1e308,
            1e-300,
            1.0,
            -3.5,
        ];
        let r = self.next();
        if r % 4 == 0 {
            SPECIALS[(r / 4) as usize % SPECIALS.len()]
        } else {
            ((r % 2000) as f64 / 1000.0 - 1.0) * scale
        }
    }
}

/// How far the group's common phase swings (max − min, ms) between `from`
/// and `to`: the phase the robots share, less the free rotation.
fn common_swing_ms(series: &[chorus::swarm::SeriesPoint], omega: f64, from: f64, to: f64) -> f64 {
    let p: Vec<f64> = series
        .iter()
        .filter(|s| s.t >= from && s.t < to)
        .map(|s| wrap_angle(s.mean_phase - omega * s.t) / omega * 1e3)
        .collect();
    let max = p.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = p.iter().copied().fold(f64::INFINITY, f64::min);
    max - min
}

/// The slowest echo of ṗ(t) = K·(p(t − τ) − p(t)): the root of
/// s + K = K·e^(−sτ) nearest the imaginary axis, by Newton's method from
/// the first harmonic of the round trip.
fn slowest_echo(k: f64, tau: f64) -> (f64, f64) {
    let (mut re, mut im) = (-0.1 / tau, 0.8 * 2.0 * PI / tau);
    for _ in 0..200 {
        // f(s) = s + K − K·e^(−sτ), f'(s) = 1 + Kτ·e^(−sτ).
        let (e_re, e_im) = {
            let m = (-re * tau).exp();
            (m * (-im * tau).cos(), m * (-im * tau).sin())
        };
        let (f_re, f_im) = (re + k - k * e_re, im - k * e_im);
        let (d_re, d_im) = (1.0 + k * tau * e_re, k * tau * e_im);
        let den = d_re * d_re + d_im * d_im;
        re -= (f_re * d_re + f_im * d_im) / den;
        im -= (f_im * d_re - f_re * d_im) / den;
    }
    (re, im)
}

/// The round trip's echo (`robot::loop_gain`). 8 robots, T = 2 s, κ = 1,
/// 1 000 ms each way, no jitter, no loss: every robot's news of the group
/// is τ = 2 s old. Pulled with the paper's N·ω·κ = 25 /s, the group's
/// common phase keeps the swing of its first seconds for ever (each round
/// trip gives back 99 % of it); with the gain held to π/τ it dies at the
/// rate of the delay equation's slowest root, e^(σ·4 s) = 0.30 every two
/// round trips, measured over 8–24 s.
#[test]
fn a_round_trip_s_echo_dies_at_the_rate_the_delay_equation_gives() {
    use chorus::swarm::{simulate, SwarmConfig};
    use chorus::sync::Prediction;
    let omega = PI;
    let base = SwarmConfig {
        robots: 8,
        duration_s: 30.0,
        latency_s: 1.0,
        prediction: Prediction::Rotation,
        seed: 1,
        ..SwarmConfig::default()
    };
    let (_, capped) = simulate(&base).expect("the lab runs");
    let tau = 2.0;
    let (sigma, w) = slowest_echo(PI / tau, tau);
    assert!(w > 0.5 * PI && w < 2.0 * PI / tau, "the first harmonic, {w}");
    let theory = (sigma * 4.0).exp();
    assert!((0.25..0.35).contains(&theory), "{theory}");
    let swings: Vec<f64> = [8.0, 12.0, 16.0, 20.0]
        .iter()
        .map(|&a| common_swing_ms(&capped, omega, a, a + 4.0))
        .collect();
    for pair in swings.windows(2) {
        let ratio = pair[1] / pair[0];
        assert!(
            (0.8 * theory..1.25 * theory).contains(&ratio),
            "the echo kept {ratio:.3} of itself over two round trips (theory {theory:.3}): {swings:?}"
        );
    }
    // The paper's gain (no pings, so no round trip measured; the limits
    // set by hand so that 1 s old news still counts).
    let paper = SwarmConfig {
        clock_sync: false,
        stale_s: 5.0,
        silence_s: 1.25,
        ..base
    };
    let (_, uncapped) = simulate(&paper).expect("the lab runs");
    let late_capped = common_swing_ms(&capped, omega, 24.0, 28.0);
    let late_paper = common_swing_ms(&uncapped, omega, 24.0, 28.0);
    assert!(late_paper > 1.0, "the paper's gain still rings: {late_paper:.3} ms");
    assert!(
        late_paper > 30.0 * late_capped,
        "held to π/τ, the ring is gone: {late_capped:.4} ms against {late_paper:.3} ms"
    );
}
