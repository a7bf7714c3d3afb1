//! The ranges every rate, period and limit a user can type must fall in,
//! checked where a configuration is made (pure). A value outside one is an
//! error naming the option, never a panic in a task that then stops
//! answering: `1 / rate` must be a period a timer can hold.

use std::ops::RangeInclusive;

/// Rates per second: broadcasts, states sent, loop iterations.
pub const RATE_HZ: RangeInclusive<f64> = 0.1..=10_000.0;
/// The oscillator's period, seconds.
pub const PERIOD_S: RangeInclusive<f64> = 0.05..=3_600.0;
/// Staleness and silence limits, seconds.
pub const LIMIT_S: RangeInclusive<f64> = 0.001..=3_600.0;
/// The coupling strength κ.
pub const KAPPA: RangeInclusive<f64> = 0.0..=1_000.0;
/// Simulated robots started on threads (`chorus demo`, the studio).
pub const LIVE_ROBOTS: RangeInclusive<f64> = 0.0..=1_000.0;
/// A sound output's latency to take away, ms.
pub const AUDIO_LATENCY_MS: RangeInclusive<f64> = 0.0..=10_000.0;

/// A value outside its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{option} must be a number from {} to {}{unit}, got {value}", range.start(), range.end())]
pub struct OutOfRange {
    /// The option, as typed (`--rate`).
    pub option: &'static str,
    /// What was given.
    pub value: f64,
    /// What is allowed.
    pub range: RangeInclusive<f64>,
    /// The unit, with its leading space (" per second").
    pub unit: &'static str,
}

/// `value` if it lies in `range` (NaN never does).
pub fn check(
    option: &'static str,
    value: f64,
    range: RangeInclusive<f64>,
    unit: &'static str,
) -> Result<f64, OutOfRange> {
    if range.contains(&value) {
        Ok(value)
    } else {
        Err(OutOfRange {
            option,
            value,
            range,
            unit,
        })
    }
}

/// A rate per second.
pub fn rate(option: &'static str, value: f64) -> Result<f64, OutOfRange> {
    check(option, value, RATE_HZ, " per second")
}

/// A staleness or silence limit, seconds.
pub fn limit(option: &'static str, value: f64) -> Result<f64, OutOfRange> {
    check(option, value, LIMIT_S, " s")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_out_of_range_name_the_option() {
        assert_eq!(rate("--rate", 50.0), Ok(50.0));
        for bad in [1e-300, 0.0, -1.0, 1e300, f64::NAN, f64::INFINITY] {
            let e = rate("--rate", bad).expect_err("out of range");
            assert!(
                e.to_string()
                    .starts_with("--rate must be a number from 0.1 to 10000 per second"),
                "{e}"
            );
        }
        assert!(limit("--stale", 0.0).is_err());
        assert_eq!(check("--kappa", 0.0, KAPPA, ""), Ok(0.0));
    }
}
