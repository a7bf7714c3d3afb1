//! The phase panel: a circle with one dot per participant, the group's mean
//! vector, and a list with each one's error against the group.

use egui::{Color32, Pos2, Stroke, Vec2};

use crate::protocol::{ClockReport, Drives, PeerMsg, Role};
use crate::sync::wrap_angle;

/// A participant as the panel shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct Participant {
    /// Name.
    pub name: String,
    /// Role.
    pub role: Role,
    /// What it drives.
    pub drives: Drives,
    /// Phase at the panel's time, rad.
    pub phase: f64,
    /// Seconds since its last state reached the server, as of now.
    pub age_s: f64,
    /// Stale: not heard from for over a second.
    pub stale: bool,
    /// Measured one-way latency of its last state, s: from the state's
    /// timestamp to its arrival at the server (the broadcast's server time
    /// less the state's age). Known when the clocks are synchronized.
    pub latency_s: Option<f64>,
    /// Error against the reference (the leader, else the group), ms.
    pub error_ms: f64,
    /// Its clock against the server's, as it measured it (ping/pong).
    pub clock: Option<ClockReport>,
    /// Its state moves (a paused leader's stands).
    pub moving: bool,
    /// Its formation place (a robot's, once the studio has placed it): its
    /// colour here and its place in the 3D view.
    pub place: Option<usize>,
    /// What it said of its body (a real robot's telemetry).
    pub body: Option<crate::protocol::Telemetry>,
}

/// One participant as one broadcast showed it.
#[derive(Debug, Clone, PartialEq)]
pub struct Sighting {
    /// The peer line.
    pub peer: PeerMsg,
    /// Local time the broadcast arrived.
    pub received_at: f64,
    /// The broadcast's time (server clock), from its mean.
    pub broadcast_time: Option<f64>,
}

/// The group as of local time `now`, which the server's clock reads as
/// `server_now`, from the latest sightings (a peer that has left keeps its
/// last one, and so ages into stale): participants sorted by name, the
/// reference phase and the fresh followers' mean vector (length r). Ages
/// are local (arrival to now); phases are carried on the server's clock,
/// the one every state is stamped in.
pub fn participants(
    sightings: &[Sighting],
    now: f64,
    server_now: f64,
    omega: f64,
) -> (Vec<Participant>, Option<f64>, (f64, f64)) {
    let mut list: Vec<Participant> = sightings
        .iter()
        .filter(|s| matches!(s.peer.role, Role::Robot | Role::Leader))
        .map(|s| {
            let p = &s.peer;
            let age_s = p.age_s + (now - s.received_at).max(0.0);
            let latency_s = s
                .broadcast_time
                .map(|b| b - p.age_s - p.state.time)
                .filter(|l| l.is_finite() && *l > -0.005);
            Participant {
                name: p.name.clone(),
                role: p.role,
                drives: p.drives,
                phase: p.phase_at(server_now),
                age_s,
                stale: age_s > 1.0,
                latency_s,
                error_ms: 0.0,
                clock: p.clock,
                moving: p.state.dx.hypot(p.state.dy) > 1e-9,
                place: None,
                body: None,
            }
        })
        .collect();
    list.sort_by(|a, b| natural_cmp(&a.name, &b.name));
    let fresh_followers: Vec<f64> = list
        .iter()
        .filter(|p| p.role == Role::Robot && !p.stale)
        .map(|p| p.phase)
        .collect();
    let (s, c) = fresh_followers
        .iter()
        .fold((0.0, 0.0), |(s, c), p| (s + p.sin(), c + p.cos()));
    let n = fresh_followers.len().max(1) as f64;
    let mean_vec = (c / n, s / n);
    let leader = list
        .iter()
        .find(|p| p.role == Role::Leader && !p.stale)
        .map(|p| p.phase);
    let reference = leader.or_else(|| (!fresh_followers.is_empty()).then(|| s.atan2(c)));
    if let Some(r) = reference {
        for p in list.iter_mut() {
            p.error_ms = wrap_angle(p.phase - r) / omega * 1000.0;
        }
    }
    (list, reference, mean_vec)
}

/// Draws the circle, `size` points across.
pub fn circle(ui: &mut egui::Ui, list: &[Participant], mean_vec: (f64, f64), size: f32) {
    let (rect, _) = ui.allocate_exact_size(Vec2::splat(size), egui::Sense::hover());
    let painter = ui.painter_at(rect);
    let c = rect.center();
    let radius = size * 0.42;
    painter.circle_stroke(c, radius, Stroke::new(1.5, Color32::from_gray(110)));
    painter.line_segment(
        [c - Vec2::X * radius, c + Vec2::X * radius],
        Stroke::new(0.5, Color32::from_gray(60)),
    );
    painter.line_segment(
        [c - Vec2::Y * radius, c + Vec2::Y * radius],
        Stroke::new(0.5, Color32::from_gray(60)),
    );
    // φ counter-clockwise from the right, as on paper.
    let at = |phase: f64, r: f32| Pos2::new(c.x + r * phase.cos() as f32, c.y - r * phase.sin() as f32);
    let mean_tip = Pos2::new(c.x + radius * mean_vec.0 as f32, c.y - radius * mean_vec.1 as f32);
    painter.arrow(c, mean_tip - c, Stroke::new(2.0, Color32::from_rgb(120, 200, 255)));
    for (i, p) in list.iter().enumerate() {
        let color = if p.stale {
            Color32::from_gray(90)
        } else if p.role == Role::Leader {
            Color32::from_rgb(255, 210, 60)
        } else {
            super::roles::place_colour(p.place.unwrap_or(i), false)
        };
        match (p.role, p.drives) {
            (Role::Leader, _) => {
                // The leader: a ring outside the circle.
                painter.circle_stroke(at(p.phase, radius + 9.0), 6.0, Stroke::new(2.5, color));
            }
            (_, Drives::Nao | Drives::Trace) => {
                // A real robot: a square.
                let pos = at(p.phase, radius);
                painter.rect_filled(egui::Rect::from_center_size(pos, Vec2::splat(10.0)), 1.0, color);
            }
            _ => {
                painter.circle_filled(at(p.phase, radius), 5.0, color);
            }
        }
    }
}

/// Names in the order people count them: `sim2` before `sim10` (runs of
/// digits compare as numbers).
pub fn natural_cmp(a: &str, b: &str) -> std::cmp::Ordering {
    fn parts(s: &str) -> Vec<(bool, &str)> {
        let mut out = Vec::new();
        let mut start = 0;
        let bytes = s.as_bytes();
        for i in 1..=bytes.len() {
            if i == bytes.len() || bytes[i].is_ascii_digit() != bytes[start].is_ascii_digit() {
                out.push((bytes[start].is_ascii_digit(), &s[start..i]));
                start = i;
            }
        }
        out
    }
    let (pa, pb) = (parts(a), parts(b));
    for (x, y) in pa.iter().zip(&pb) {
        let o = match (x.0, y.0) {
            (true, true) => {
                let (tx, ty) = (x.1.trim_start_matches('0'), y.1.trim_start_matches('0'));
                tx.len().cmp(&ty.len()).then(tx.cmp(ty))
            }
            _ => x.1.cmp(y.1),
        };
        if o != std::cmp::Ordering::Equal {
            return o;
        }
    }
    pa.len().cmp(&pb.len()).then(a.cmp(b))
}

/// The colour of an error against the leader (or the group), ms, by the
/// health thresholds: within "in sync" plain, within ten times it amber,
/// past it red.
pub fn error_colour(ui: &egui::Ui, error_ms: f64, th: &crate::sync::health::Thresholds) -> Color32 {
    let e = error_ms.abs();
    if e <= th.in_sync_ms {
        ui.visuals().text_color()
    } else if e <= 10.0 * th.in_sync_ms {
        Color32::from_rgb(230, 170, 60)
    } else {
        Color32::from_rgb(235, 85, 75)
    }
}

/// A real robot's body, short (battery and the hottest joint), amber or
/// red past the alarms' limits, the rest in its tooltip.
fn body(ui: &mut egui::Ui, p: &Participant) {
    let Some(b) = &p.body else {
        ui.weak("—");
        return;
    };
    let limits = crate::sync::alarms::Limits::default();
    let mut text = Vec::new();
    if let Some(v) = b.battery {
        text.push(format!("{:.0}%", v * 100.0));
    }
    if let Some((c, _)) = &b.hottest {
        text.push(format!("{c:.0}°C"));
    }
    if b.posture == crate::protocol::Posture::Fallen {
        text.push("FALLEN".into());
    }
    if !b.link_up {
        text.push("no NAOqi".into());
    }
    let bad = b.posture == crate::protocol::Posture::Fallen
        || !b.link_up
        || b.battery.is_some_and(|v| v < limits.low_battery)
        || b.hottest.as_ref().is_some_and(|(c, _)| *c >= limits.hot_c);
    let text = if text.is_empty() {
        "—".to_string()
    } else {
        text.join(" ")
    };
    let r = if p.stale {
        ui.weak(text)
    } else if bad {
        ui.colored_label(Color32::from_rgb(235, 85, 75), text)
    } else {
        ui.label(text)
    };
    r.on_hover_text(format!(
        "battery {}, hottest joint {}, stiffness {}, {}, NAOqi {}",
        b.battery.map_or("unknown".into(), |v| format!("{:.0} %", v * 100.0)),
        b.hottest
            .as_ref()
            .map_or("unknown".into(), |(c, j)| format!("{j} {c:.1} °C")),
        b.stiffness.map_or("unknown".into(), |v| format!("{v:.2}")),
        b.posture.as_str(),
        if b.link_up { "up" } else { "down" }
    ));
}

/// The list beside the circle.
pub fn table(ui: &mut egui::Ui, list: &[Participant]) {
    let th = crate::sync::health::Thresholds::default();
    let leader_paused = list.iter().any(|p| p.role == Role::Leader && !p.stale && !p.moving);
    egui::Grid::new("phase-table")
        .striped(true)
        .num_columns(7)
        .show(ui, |ui| {
            for h in ["name", "role", "error", "age", "latency", "clock", "body"] {
                ui.strong(h);
            }
            ui.end_row();
            for p in list {
                let weak = |ui: &mut egui::Ui, text: String| {
                    if p.stale {
                        ui.weak(text);
                    } else {
                        ui.label(text);
                    }
                };
                ui.horizontal(|ui| {
                    match (p.role, p.place) {
                        (Role::Robot, Some(place)) => super::roles::swatch(ui, place, p.stale),
                        _ => {
                            ui.add_space(12.0 + ui.spacing().item_spacing.x);
                        }
                    }
                    weak(ui, p.name.clone());
                });
                let role = match (p.role, p.drives) {
                    (Role::Leader, _) => "leader",
                    (_, Drives::Nao) => "NAO",
                    (_, Drives::Trace) => "real (trace)",
                    (_, Drives::Sim) => "sim",
                    _ => "robot",
                };
                weak(ui, role.to_string());
                // The error against the leader, coloured by threshold; with
                // the leader paused, every row says so.
                let error = if leader_paused && p.role == Role::Robot {
                    format!("{:+.1} ms (paused)", p.error_ms)
                } else {
                    format!("{:+.1} ms", p.error_ms)
                };
                if p.stale {
                    ui.weak(error);
                } else {
                    ui.colored_label(error_colour(ui, p.error_ms, &th), error);
                }
                weak(ui, format!("{:.0} ms", p.age_s * 1000.0));
                weak(
                    ui,
                    p.latency_s
                        .map_or("—".to_string(), |l| format!("{:.0} ms", l.max(0.0) * 1000.0)),
                );
                // The offset to the server's clock it measured: what it adds
                // to its own clock to stamp its states.
                match p.clock {
                    Some(c) => {
                        let text = format!("{:+.1} ms", c.offset_s * 1e3);
                        let r = if p.stale { ui.weak(text) } else { ui.label(text) };
                        r.on_hover_text(format!(
                            "its clock against the server's: offset {:+.3} ms ± {:.3} ms, shortest round trip {:.2} ms, drift {:+.1} ppm",
                            c.offset_s * 1e3,
                            c.uncertainty_s * 1e3,
                            c.round_trip_s * 1e3,
                            c.drift_ppm
                        ));
                    }
                    None => weak(ui, "—".to_string()),
                }
                body(ui, p);
                ui.end_row();
            }
        });
}

#[cfg(test)]
mod tests {
    use super::natural_cmp;

    #[test]
    fn names_sort_as_people_count() {
        let mut names = vec!["sim10", "sim2", "nao", "sim1", "sim02b", "r9", "r10"];
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(names, ["nao", "r9", "r10", "sim1", "sim2", "sim02b", "sim10"]);
    }
}
