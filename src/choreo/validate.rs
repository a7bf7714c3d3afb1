//! What is wrong with a choreography before it reaches a robot: errors (it
//! must not be played) apart from warnings (it plays, but not as written).

use super::model::{Choreography, Sampler, Tangent};
use super::nao::{head_pitch_range, Joint};

/// How bad a finding is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Severity {
    /// Plays, but not as written (the motor cannot follow, a key is cut).
    Warning,
    /// Must not be played.
    Error,
}

/// One finding: where and what.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Finding {
    /// Error or warning.
    pub severity: Severity,
    /// The track's joint name (empty for the whole file).
    pub track: String,
    /// Dance time, s (None for the whole track or file).
    pub time_s: Option<f64>,
    /// What.
    pub message: String,
}

impl std::fmt::Display for Finding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let sev = match self.severity {
            Severity::Error => "error",
            Severity::Warning => "warning",
        };
        write!(f, "{sev}: ")?;
        if !self.track.is_empty() {
            write!(f, "{}", self.track)?;
        }
        if let Some(t) = self.time_s {
            write!(f, " at {t:.3} s")?;
        }
        write!(f, ": {}", self.message)
    }
}

/// The curve is checked between keys every this many seconds.
const STEP_S: f64 = 0.01;

/// How far past a joint's limit a value may lie and still be at it, rad:
/// the joint tables (`choreo::nao`) give radians to four decimals, while
/// Choregraphe keeps its limits in tenths of a degree, so a key at
/// Choregraphe's LElbowRoll limit of −88.5° (−1.544616 rad) is past the
/// table's −1.5446 by 1.6e-5. Half a unit of the tables' last decimal and a
/// margin: 1e-4 rad, 0.006°.
pub const LIMIT_TOLERANCE_RAD: f64 = 1e-4;

/// Every finding, errors first, then by track and time.
pub fn validate(c: &Choreography) -> Vec<Finding> {
    let mut out = Vec::new();
    let mut push = |severity, track: &str, time_s, message: String| {
        out.push(Finding {
            severity,
            track: track.to_string(),
            time_s,
            message,
        })
    };
    if !(c.duration_s.is_finite() && c.duration_s > 0.0) {
        push(
            Severity::Error,
            "",
            None,
            format!("duration_s must be positive, got {}", c.duration_s),
        );
    }
    if c.cycles == 0 {
        push(Severity::Error, "", None, "cycles must be at least 1".into());
    }
    if let Some(g) = c.music.as_ref().and_then(|m| m.grid.as_ref()) {
        if let Some(i) = g.beats.iter().position(|b| !(b.is_finite() && *b >= 0.0)) {
            push(
                Severity::Error,
                "",
                None,
                format!("music.grid.beats[{i}] is {}: a beat is a time ≥ 0 s", g.beats[i]),
            );
        } else if let Some(i) = g.beats.windows(2).position(|w| !(w[1] > w[0])) {
            push(
                Severity::Error,
                "",
                None,
                format!(
                    "music.grid.beats[{}] = {} s does not come after the beat before ({} s)",
                    i + 1,
                    g.beats[i + 1],
                    g.beats[i]
                ),
            );
        }
        if let Some(i) = g.downbeats.windows(2).position(|w| !(w[1] > w[0])) {
            push(
                Severity::Error,
                "",
                None,
                format!(
                    "music.grid.downbeats[{}] = {} s does not come after the one before ({} s)",
                    i + 1,
                    g.downbeats[i + 1],
                    g.downbeats[i]
                ),
            );
        }
        if let Some(d) = g.downbeats.iter().find(|d| !g.beats.contains(d)) {
            push(
                Severity::Error,
                "",
                None,
                format!("music.grid.downbeats has {d} s, which is none of the beats"),
            );
        }
    }
    if c.robot != super::model::NAO_H25 {
        push(
            Severity::Error,
            "",
            None,
            format!("unknown robot model `{}` (expected \"NAO H25\")", c.robot),
        );
    }
    let mut seen = std::collections::HashSet::new();
    for track in &c.tracks {
        let name = track.joint.as_str();
        let Some(joint) = Joint::from_name(name) else {
            push(
                Severity::Error,
                name,
                None,
                "unknown joint: the NAO H25 has no such joint".into(),
            );
            continue;
        };
        if !seen.insert(name) {
            push(Severity::Error, name, None, "a second track for this joint".into());
        }
        let spec = joint.spec();
        for (i, k) in track.keys.iter().enumerate() {
            if !(k.t.is_finite() && k.v.is_finite()) {
                push(
                    Severity::Error,
                    name,
                    Some(k.t),
                    format!("key {i} is not a finite number"),
                );
                continue;
            }
            if let Some(prev) = i.checked_sub(1).map(|p| track.keys[p]) {
                if !(k.t > prev.t) {
                    push(
                        Severity::Error,
                        name,
                        Some(k.t),
                        format!("keys out of order: key {i} is not after key {}", i - 1),
                    );
                }
            }
            if k.t < 0.0 || k.t > c.duration_s + 1e-9 {
                push(
                    Severity::Error,
                    name,
                    Some(k.t),
                    format!("key {i} is outside the dance (0 to {} s)", c.duration_s),
                );
            }
            if !(k.v >= spec.min - LIMIT_TOLERANCE_RAD && k.v <= spec.max + LIMIT_TOLERANCE_RAD) {
                push(
                    Severity::Error,
                    name,
                    Some(k.t),
                    format!(
                        "value {:.6} outside the joint's limits {:.6} to {:.6}",
                        k.v, spec.min, spec.max
                    ),
                );
            }
            for t in [k.left, k.right] {
                if let Tangent::Bezier(dt, dv) = t {
                    if !(dt.is_finite() && dv.is_finite()) {
                        push(
                            Severity::Error,
                            name,
                            Some(k.t),
                            format!("key {i} has a handle that is not finite"),
                        );
                    }
                }
            }
        }
    }
    // The curves between keys: limits, speeds, HeadPitch by HeadYaw.
    let sampler = Sampler::new(c);
    if c.duration_s.is_finite() && c.duration_s > 0.0 {
        let steps = ((c.duration_s / STEP_S).ceil() as usize).min(10_000_000);
        for joint in sampler.animated() {
            let spec = joint.spec();
            let (mut over_limit, mut over_speed) = (None, None::<(f64, f64)>);
            let mut prev = sampler.value(joint, 0.0).unwrap_or(0.0);
            for s in 1..=steps {
                let t = (s as f64 * STEP_S).min(c.duration_s);
                let v = sampler.value(joint, t).unwrap_or(prev);
                if over_limit.is_none() && !(v >= spec.min - LIMIT_TOLERANCE_RAD && v <= spec.max + LIMIT_TOLERANCE_RAD)
                {
                    over_limit = Some((t, v));
                }
                let speed = (v - prev).abs() / STEP_S;
                if speed > spec.max_speed && over_speed.is_none_or(|(_, s0)| speed > s0) {
                    over_speed = Some((t, speed));
                }
                prev = v;
            }
            if let Some((t, v)) = over_limit {
                push(
                    Severity::Error,
                    spec.name,
                    Some(t),
                    format!(
                        "the curve between keys reaches {v:.6}, outside the limits {:.6} to {:.6}",
                        spec.min, spec.max
                    ),
                );
            }
            if let Some((t, speed)) = over_speed {
                push(
                    Severity::Warning,
                    spec.name,
                    Some(t),
                    format!(
                        "speed up to {speed:.2}/s, above the motor's maximum {:.2}/s: the robot will lag",
                        spec.max_speed
                    ),
                );
            }
        }
        if sampler.value(Joint::HeadPitch, 0.0).is_some() || sampler.value(Joint::HeadYaw, 0.0).is_some() {
            for s in 0..=steps {
                let t = (s as f64 * STEP_S).min(c.duration_s);
                let yaw = sampler.value(Joint::HeadYaw, t).unwrap_or(0.0);
                let pitch = sampler.value(Joint::HeadPitch, t).unwrap_or(0.0);
                let (lo, hi) = head_pitch_range(yaw);
                if !(pitch >= lo - 1e-6 && pitch <= hi + 1e-6) {
                    push(
                        Severity::Error,
                        "HeadPitch",
                        Some(t),
                        format!("{pitch:.4} is outside {lo:.4} to {hi:.4}, the range allowed at HeadYaw {yaw:.4} (the head would hit the shell)"),
                    );
                    break;
                }
            }
        }
    }
    out.sort_by(|a, b| {
        b.severity
            .cmp(&a.severity)
            .then(a.track.cmp(&b.track))
            .then(a.time_s.unwrap_or(-1.0).total_cmp(&b.time_s.unwrap_or(-1.0)))
    });
    out
}
