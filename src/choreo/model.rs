//! A choreography: tracks of keys per joint, and the sampler that turns it
//! into poses at a time or at an oscillator phase.

use serde::{Deserialize, Serialize};

use super::nao::{Joint, Pose, JOINT_COUNT};

/// How a key's curve leaves it (right) or reaches it (left).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub enum Tangent {
    /// Choregraphe's auto-Bézier: a third of the way to the neighbour,
    /// along the slope through both neighbours, flat at extrema and at the
    /// ends, and shortened so the curve never overshoots a neighbour.
    #[default]
    Auto,
    /// A straight line to the neighbour (on both sides of a segment; with a
    /// Bézier handle on the other side, that side's handle is on the key).
    Linear,
    /// The value holds until the next key (on the right side; on the left
    /// it is read as linear).
    Constant,
    /// An explicit handle (Δt in s, Δvalue), relative to the key; kept
    /// between the key and its neighbour in time.
    Bezier(f64, f64),
}

impl Tangent {
    fn is_auto(&self) -> bool {
        *self == Tangent::Auto
    }
}

/// One key of a track.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Key {
    /// Time in the dance, s.
    pub t: f64,
    /// Value: rad (hands 0..1).
    pub v: f64,
    /// How the curve reaches it.
    #[serde(default, skip_serializing_if = "Tangent::is_auto")]
    pub left: Tangent,
    /// How the curve leaves it.
    #[serde(default, skip_serializing_if = "Tangent::is_auto")]
    pub right: Tangent,
}

impl Key {
    /// An auto-Bézier key.
    pub fn auto(t: f64, v: f64) -> Self {
        Self {
            t,
            v,
            left: Tangent::Auto,
            right: Tangent::Auto,
        }
    }
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// One joint's keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Track {
    /// NAOqi joint name.
    pub joint: String,
    /// A muted track is kept but not played.
    #[serde(default, skip_serializing_if = "is_false")]
    pub mute: bool,
    /// Keys in time order.
    pub keys: Vec<Key>,
}

/// The music a dance is set to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Music {
    /// Audio file, relative to the choreography file (empty: none yet).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub file: String,
    /// Tempo, beats per minute, if known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bpm: Option<f64>,
    /// Where the dance's time 0 is in the music, s.
    #[serde(default)]
    pub offset_s: f64,
    /// The music's beat grid as the choreographer corrected it: the studio's
    /// strip, the preview and `chorus leader` use it instead of the
    /// analysis (`chorus tempo`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid: Option<BeatGrid>,
}

/// Beats and bar starts of a piece of music, s on the music's time line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeatGrid {
    /// Every beat, increasing.
    pub beats: Vec<f64>,
    /// The beats that start a bar.
    pub downbeats: Vec<f64>,
}

/// The robot model every choreography names.
pub const NAO_H25: &str = "NAO H25";

fn nao_h25() -> String {
    NAO_H25.to_string()
}

fn one() -> u32 {
    1
}

/// A keyframed dance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Choreography {
    /// Format version (1).
    #[serde(default = "one")]
    pub format: u32,
    /// Its name.
    pub name: String,
    /// The robot model, `"NAO H25"`.
    #[serde(default = "nao_h25")]
    pub robot: String,
    /// Length, s.
    pub duration_s: f64,
    /// Oscillator cycles it spans: the period is duration / cycles.
    pub cycles: u32,
    /// Music, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub music: Option<Music>,
    /// One track per joint.
    pub tracks: Vec<Track>,
}

impl Choreography {
    /// The oscillator period, s.
    pub fn period_s(&self) -> f64 {
        self.duration_s / f64::from(self.cycles.max(1))
    }

    /// The number of keys, over every track.
    pub fn key_count(&self) -> usize {
        self.tracks.iter().map(|t| t.keys.len()).sum()
    }

    /// The track of a joint, if any.
    pub fn track(&self, joint: &str) -> Option<&Track> {
        self.tracks.iter().find(|t| t.joint == joint)
    }

    /// The dance time at phase `phi` of cycle `cycle` (the cycle index is
    /// taken modulo the dance's cycles, so a show loops it): design.md §1,
    /// t = (k + φ/2π)·T.
    pub fn time_at_phase(&self, cycle: u64, phi: f64) -> f64 {
        time_at_phase(self.cycles, self.duration_s, cycle, phi)
    }
}

/// t = (k mod cycles + φ/2π)·T with T = duration / cycles.
fn time_at_phase(cycles: u32, duration_s: f64, cycle: u64, phi: f64) -> f64 {
    let cycles = cycles.max(1);
    let s = phi.rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU;
    let k = (cycle % u64::from(cycles)) as f64;
    ((k + s) * duration_s / f64::from(cycles)).min(duration_s)
}

/// One piece of a track between two keys, ready to evaluate.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Segment {
    /// The value holds.
    Hold { t0: f64, v: f64 },
    /// y(s) = y0 + y1 s + y2 s² + y3 s³ with s = (t − t0)·inv (time linear in s).
    Linear { t0: f64, inv: f64, y: [f64; 4] },
    /// x(s) and y(s) both cubic: solve x(s) = t first.
    Cubic { t0: f64, x: [f64; 4], y: [f64; 4] },
}

/// A resolved handle: (Δt, Δv) from the key.
type Handle = (f64, f64);

/// The auto tangents of key `i`: Choregraphe's rule (libalmath's
/// `computeBezierAutoTangents`), anti-overshoot included.
fn auto_handles(keys: &[Key], i: usize) -> (Handle, Handle) {
    let k = keys[i];
    let prev = i.checked_sub(1).map(|p| keys[p]);
    let next = keys.get(i + 1).copied();
    let alpha = 1.0 / 3.0;
    let mut beta = 0.0;
    if let (Some(p), Some(n)) = (prev, next) {
        if (k.v - p.v) * (n.v - k.v) > 0.0 && n.t > p.t {
            beta = (n.v - p.v) / (n.t - p.t);
            let h = alpha * (n.t - k.t) * beta;
            if h.abs() > (n.v - k.v).abs() {
                beta *= (n.v - k.v) / h;
            }
            let h = alpha * (k.t - p.t) * beta;
            if h.abs() > (k.v - p.v).abs() {
                beta *= (k.v - p.v) / h;
            }
        }
    }
    let dl = prev.map_or(0.0, |p| k.t - p.t);
    let dr = next.map_or(0.0, |n| n.t - k.t);
    ((-alpha * dl, -alpha * beta * dl), (alpha * dr, alpha * beta * dr))
}

/// The handles of every key, resolved (auto computed, explicit clamped into
/// the neighbour interval, linear as a zero handle).
pub fn resolved_handles(keys: &[Key]) -> Vec<(Handle, Handle)> {
    (0..keys.len())
        .map(|i| {
            let (auto_l, auto_r) = auto_handles(keys, i);
            let k = keys[i];
            let dl = i.checked_sub(1).map_or(0.0, |p| k.t - keys[p].t);
            let dr = keys.get(i + 1).map_or(0.0, |n| n.t - k.t);
            let left = match k.left {
                Tangent::Auto => auto_l,
                Tangent::Linear | Tangent::Constant => (0.0, 0.0),
                Tangent::Bezier(dt, dv) => (dt.clamp(-dl, 0.0), dv),
            };
            let right = match k.right {
                Tangent::Auto => auto_r,
                Tangent::Linear | Tangent::Constant => (0.0, 0.0),
                Tangent::Bezier(dt, dv) => (dt.clamp(0.0, dr), dv),
            };
            (left, right)
        })
        .collect()
}

fn bezier_power(p0: f64, p1: f64, p2: f64, p3: f64) -> [f64; 4] {
    [
        p0,
        3.0 * (p1 - p0),
        3.0 * (p0 - 2.0 * p1 + p2),
        p3 - p0 + 3.0 * (p1 - p2),
    ]
}

fn poly(c: &[f64; 4], s: f64) -> f64 {
    c[0] + s * (c[1] + s * (c[2] + s * c[3]))
}

fn poly_d(c: &[f64; 4], s: f64) -> f64 {
    c[1] + s * (2.0 * c[2] + s * 3.0 * c[3])
}

impl Segment {
    fn between(a: &Key, b: &Key, ha: Handle, hb: Handle) -> Self {
        if a.right == Tangent::Constant || !(b.t > a.t) {
            return Segment::Hold { t0: a.t, v: a.v };
        }
        let d = b.t - a.t;
        // A linear side puts its handle on the key (Choregraphe's rule).
        let (x1, y1) = (a.t + ha.0, a.v + ha.1);
        let (x2, y2) = (b.t + hb.0, b.v + hb.1);
        let x = bezier_power(a.t, x1, x2, b.t);
        let y = bezier_power(a.v, y1, y2, b.v);
        let third = d / 3.0;
        let time_linear =
            ((x1 - a.t) - third).abs() < 1e-12 * d.max(1.0) && ((b.t - x2) - third).abs() < 1e-12 * d.max(1.0);
        if time_linear {
            Segment::Linear {
                t0: a.t,
                inv: 1.0 / d,
                y,
            }
        } else if a.right == Tangent::Linear && b.left == Tangent::Linear {
            Segment::Linear {
                t0: a.t,
                inv: 1.0 / d,
                y: [a.v, b.v - a.v, 0.0, 0.0],
            }
        } else {
            Segment::Cubic { t0: a.t, x, y }
        }
    }

    fn start(&self) -> f64 {
        match *self {
            Segment::Hold { t0, .. } | Segment::Linear { t0, .. } | Segment::Cubic { t0, .. } => t0,
        }
    }

    fn eval(&self, t: f64) -> f64 {
        match *self {
            Segment::Hold { v, .. } => v,
            Segment::Linear { t0, inv, y } => poly(&y, ((t - t0) * inv).clamp(0.0, 1.0)),
            Segment::Cubic { x, y, .. } => {
                // x(s) is monotone (handles within the interval): Newton from
                // the linear guess, bisection when Newton would leave [0, 1].
                let span = x[1] + x[2] + x[3];
                let mut s = if span > 0.0 {
                    ((t - x[0]) / span).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (mut lo, mut hi) = (0.0, 1.0);
                for _ in 0..24 {
                    let f = poly(&x, s) - t;
                    if f.abs() < 1e-12 {
                        break;
                    }
                    if f > 0.0 {
                        hi = s;
                    } else {
                        lo = s;
                    }
                    let d = poly_d(&x, s);
                    let next = if d > 1e-12 { s - f / d } else { f64::NAN };
                    s = if next > lo && next < hi { next } else { 0.5 * (lo + hi) };
                }
                poly(&y, s)
            }
        }
    }
}

/// One track, resolved for sampling.
#[derive(Debug, Clone, PartialEq)]
struct TrackSampler {
    starts: Vec<f64>,
    segments: Vec<Segment>,
    first: (f64, f64),
    last: (f64, f64),
}

impl TrackSampler {
    fn new(keys: &[Key]) -> Option<Self> {
        let (first, last) = (keys.first()?, keys.last()?);
        let handles = resolved_handles(keys);
        let segments: Vec<Segment> = keys
            .windows(2)
            .enumerate()
            .map(|(i, w)| Segment::between(&w[0], &w[1], handles[i].1, handles[i + 1].0))
            .collect();
        Some(Self {
            starts: segments.iter().map(Segment::start).collect(),
            segments,
            first: (first.t, first.v),
            last: (last.t, last.v),
        })
    }

    fn value(&self, t: f64) -> f64 {
        if !(t > self.first.0) {
            return self.first.1;
        }
        if t >= self.last.0 {
            return self.last.1;
        }
        let i = self.starts.partition_point(|&s| s <= t).saturating_sub(1);
        self.segments[i].eval(t)
    }
}

/// A choreography compiled for fast sampling.
#[derive(Debug, Clone, PartialEq)]
pub struct Sampler {
    tracks: Vec<(usize, TrackSampler)>,
    duration_s: f64,
    cycles: u32,
}

impl Sampler {
    /// Compiles the playable tracks: known NAO joints, not muted, with keys
    /// (validation reports the others). Keys are taken in time order.
    pub fn new(c: &Choreography) -> Self {
        let mut tracks = Vec::new();
        for t in &c.tracks {
            let Some(j) = Joint::from_name(&t.joint) else { continue };
            if t.mute {
                continue;
            }
            let mut keys: Vec<Key> = t
                .keys
                .iter()
                .copied()
                .filter(|k| k.t.is_finite() && k.v.is_finite())
                .collect();
            keys.sort_by(|a, b| a.t.total_cmp(&b.t));
            if let Some(s) = TrackSampler::new(&keys) {
                tracks.push((j.index(), s));
            }
        }
        Self {
            tracks,
            duration_s: c.duration_s,
            cycles: c.cycles,
        }
    }

    /// The joints it animates.
    pub fn animated(&self) -> Vec<Joint> {
        let mut v: Vec<Joint> = self.tracks.iter().map(|(i, _)| super::nao::ALL[*i]).collect();
        v.sort();
        v
    }

    /// The value of one joint at time `t`, if animated.
    pub fn value(&self, joint: Joint, t: f64) -> Option<f64> {
        self.tracks
            .iter()
            .find(|(i, _)| *i == joint.index())
            .map(|(_, s)| s.value(t))
    }

    /// Every joint at time `t` (s); joints without a track are NaN.
    pub fn pose(&self, t: f64) -> Pose {
        let mut p = [f64::NAN; JOINT_COUNT];
        self.pose_into(t, &mut p);
        p
    }

    /// As [`pose`](Self::pose), into `out` (only animated joints written).
    pub fn pose_into(&self, t: f64, out: &mut Pose) {
        for (i, s) in &self.tracks {
            out[*i] = s.value(t);
        }
    }

    /// The pose at phase `phi` of cycle `cycle` (modulo the dance's cycles).
    pub fn pose_at_phase(&self, cycle: u64, phi: f64) -> Pose {
        self.pose(self.time_at_phase(cycle, phi))
    }

    /// The dance time at a phase (see [`Choreography::time_at_phase`]).
    pub fn time_at_phase(&self, cycle: u64, phi: f64) -> f64 {
        time_at_phase(self.cycles, self.duration_s, cycle, phi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(keys: Vec<Key>) -> Choreography {
        Choreography {
            format: 1,
            name: "t".into(),
            robot: NAO_H25.into(),
            duration_s: 4.0,
            cycles: 2,
            music: None,
            tracks: vec![Track {
                joint: "HeadYaw".into(),
                mute: false,
                keys,
            }],
        }
    }

    fn at(c: &Choreography, t: f64) -> f64 {
        Sampler::new(c).value(Joint::HeadYaw, t).expect("animated")
    }

    #[test]
    fn auto_keys_are_flat_at_extrema_and_never_overshoot() {
        let c = track(vec![Key::auto(0.0, 0.0), Key::auto(1.0, 1.0), Key::auto(2.0, 0.0)]);
        // Flat ends and a flat extremum: the midpoint is the mean.
        assert!((at(&c, 0.5) - 0.5).abs() < 1e-12);
        assert_eq!(at(&c, 1.0), 1.0);
        for i in 0..=200 {
            let v = at(&c, i as f64 * 0.01);
            assert!((0.0..=1.0).contains(&v), "overshoot {v}");
        }
        // A monotone run: the middle key's tangent follows the neighbours'
        // slope, shortened so as not to overshoot the close neighbour.
        let c = track(vec![Key::auto(0.0, 0.0), Key::auto(1.0, 0.9), Key::auto(2.0, 1.0)]);
        let h = resolved_handles(&c.tracks[0].keys);
        // beta = (1 − 0)/2 = 0.5; right handle 0.5/3 = 0.1667 > 0.1 left → clamp to 0.1 / (1/3).
        assert!((h[1].1 .1 - 0.1).abs() < 1e-12, "{:?}", h[1]);
        for i in 0..=200 {
            let v = at(&c, i as f64 * 0.01);
            assert!((0.0..=1.0 + 1e-12).contains(&v), "overshoot {v} at {}", i as f64 * 0.01);
        }
        // Held before the first and after the last key.
        assert_eq!(at(&c, -1.0), 0.0);
        assert_eq!(at(&c, 9.0), 1.0);
    }

    #[test]
    fn constant_linear_and_explicit_bezier() {
        let mut keys = vec![Key::auto(0.0, 0.0), Key::auto(1.0, 1.0), Key::auto(2.0, 3.0)];
        keys[0].right = Tangent::Constant;
        keys[1].left = Tangent::Linear;
        keys[1].right = Tangent::Linear;
        keys[2].left = Tangent::Linear;
        let c = track(keys.clone());
        assert_eq!(at(&c, 0.99), 0.0);
        assert!((at(&c, 1.5) - 2.0).abs() < 1e-12);
        // An explicit handle that pulls the curve: solve x(s) = t.
        keys[1].right = Tangent::Bezier(0.5, 0.0);
        keys[2].left = Tangent::Bezier(-0.1, -1.0);
        let c = track(keys);
        let s = Sampler::new(&c);
        let mut last = 0.0;
        for i in 100..=200 {
            let v = s.value(Joint::HeadYaw, i as f64 * 0.01).expect("animated");
            assert!(v.is_finite() && v + 1e-9 >= last, "monotone here: {v} after {last}");
            last = v;
        }
        // Continuity at the keys.
        assert!((s.value(Joint::HeadYaw, 1.0 + 1e-9).expect("a") - 1.0).abs() < 1e-6);
        assert!((s.value(Joint::HeadYaw, 2.0 - 1e-9).expect("a") - 3.0).abs() < 1e-6);
    }

    #[test]
    fn phase_maps_onto_cycles() {
        let c = track(vec![Key::auto(0.0, 0.0), Key::auto(4.0, 4.0)]);
        assert_eq!(c.period_s(), 2.0);
        assert_eq!(c.time_at_phase(0, 0.0), 0.0);
        assert!((c.time_at_phase(1, std::f64::consts::PI) - 3.0).abs() < 1e-12);
        assert!((c.time_at_phase(3, -std::f64::consts::FRAC_PI_2) - 3.5).abs() < 1e-12);
        let s = Sampler::new(&c);
        assert_eq!(s.time_at_phase(1, 1.0), c.time_at_phase(1, 1.0));
        assert_eq!(s.pose_at_phase(0, 0.0)[Joint::HeadYaw.index()], 0.0);
        assert!(s.pose(1.0)[Joint::HeadPitch.index()].is_nan(), "no track: NaN");
    }
}
