//! Wall-clock time as the protocol carries it: seconds since the Unix epoch
//! on the shared (NTP) clock.

use std::time::{SystemTime, UNIX_EPOCH};

/// Now, in Unix seconds. A clock set before 1970 reads as 0.
pub fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}
