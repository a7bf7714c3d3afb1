//! The authoring views: the dope sheet (a row per joint, grouped by body
//! part, keys as diamonds, the playhead, the beat grid with snapping, the
//! oscillator cycles, the validator's findings) and the curve view of the
//! selected joints with their Bézier handles. They draw a [`Document`] and
//! turn the pointer into its edits; a drag shows where the keys go and
//! makes one edit (one undo step) on release.

use crate::choreo::edit::{Document, KeyRef};
use crate::choreo::model::resolved_handles;
use crate::choreo::nao::{Joint, Part, ALL};
use crate::choreo::{Sampler, Severity};

const PARTS: [(Part, &str); 5] = [
    (Part::Head, "Head"),
    (Part::LArm, "LArm"),
    (Part::RArm, "RArm"),
    (Part::LLeg, "LLeg"),
    (Part::RLeg, "RLeg"),
];
/// Height of a joint's row, points.
pub const ROW_H: f32 = 15.0;
/// Height of a body part's header row.
pub const HEADER_H: f32 = 17.0;
/// Height of the time ruler.
pub const RULER_H: f32 = 20.0;
/// Width of the joint names.
pub const NAME_W: f32 = 112.0;
/// A key or a handle is hit within this many points.
const HIT: f32 = 5.0;
/// A time on the ruler, on the frame grid from 0 (Choregraphe's 25 a
/// second) and within the dance: a click at the left edge is 0, not a
/// fraction of a frame.
pub fn on_frame(t: f64, duration: f64) -> f64 {
    let f = super::author::FRAME_S;
    ((t / f).round() * f).clamp(0.0, duration)
}

/// A dragged key snaps to a beat within this many points.
const SNAP: f32 = 8.0;

/// What the views remember between frames.
#[derive(Debug, Clone)]
pub struct TimelineState {
    /// Points per second.
    pub zoom: f32,
    /// The time at the left edge, s.
    pub scroll_s: f64,
    /// Folded body parts.
    pub folded: [bool; 5],
    /// Snap dragged keys to beats.
    pub snap: bool,
    drag: Option<Drag>,
}

impl Default for TimelineState {
    fn default() -> Self {
        Self {
            zoom: 60.0,
            scroll_s: 0.0,
            folded: [false; 5],
            snap: true,
            drag: None,
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Drag {
    /// A box from this point (screen).
    Box { from: egui::Pos2 },
    /// The selection, grabbed at this key's time.
    Keys { grab_t: f64, dt: f64 },
    /// The playhead.
    Playhead,
    /// A key's value in the curve view.
    Value { dv: f64 },
    /// A key's handle in the curve view.
    Handle { key: KeyRef, right: bool, at: (f64, f64) },
}

/// One row of the dope sheet.
enum Row {
    Part(usize),
    Joint(Joint),
}

fn rows(state: &TimelineState) -> Vec<Row> {
    let mut out = Vec::new();
    for (pi, (part, _)) in PARTS.iter().enumerate() {
        out.push(Row::Part(pi));
        if !state.folded[pi] {
            out.extend(ALL.iter().filter(|j| j.spec().part == *part).map(|j| Row::Joint(*j)));
        }
    }
    out
}

fn row_height(r: &Row) -> f32 {
    match r {
        Row::Part(_) => HEADER_H,
        Row::Joint(_) => ROW_H,
    }
}

/// The time at screen x, and back.
#[derive(Clone, Copy)]
struct TimeAxis {
    left: f32,
    zoom: f32,
    scroll: f64,
}

impl TimeAxis {
    fn x(&self, t: f64) -> f32 {
        self.left + ((t - self.scroll) as f32) * self.zoom
    }
    fn t(&self, x: f32) -> f64 {
        self.scroll + f64::from((x - self.left) / self.zoom)
    }
}

fn diamond(painter: &egui::Painter, c: egui::Pos2, r: f32, fill: egui::Color32, stroke: egui::Stroke) {
    let pts = vec![
        egui::pos2(c.x, c.y - r),
        egui::pos2(c.x + r, c.y),
        egui::pos2(c.x, c.y + r),
        egui::pos2(c.x - r, c.y),
    ];
    painter.add(egui::Shape::convex_polygon(pts, fill, stroke));
}

/// Snaps `t` to the nearest beat within [`SNAP`] points.
fn snap(t: f64, beats: &[f64], axis: &TimeAxis) -> f64 {
    let i = beats.partition_point(|b| *b < t);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|i| beats.get(i).copied())
        .filter(|b| (axis.x(*b) - axis.x(t)).abs() <= SNAP)
        .min_by(|a, b| (a - t).abs().total_cmp(&(b - t).abs()))
        .unwrap_or(t)
}

/// The dope sheet. `beats` are in dance time; `playhead` is moved by a
/// click or a drag on the ruler. Returns a line for the status bar when an
/// edit was made.
pub fn dope_sheet(
    ui: &mut egui::Ui,
    doc: &mut Document,
    state: &mut TimelineState,
    playhead: &mut f64,
    beats: &[f64],
    period_s: f64,
) -> Option<String> {
    let rows = rows(state);
    let height = RULER_H + rows.iter().map(row_height).sum::<f32>();
    let width = ui.available_width().max(200.0);
    let (rect, response) = ui.allocate_exact_size(egui::vec2(width, height), egui::Sense::click_and_drag());
    response.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Canvas, true, "dope sheet"));
    let painter = ui.painter_at(rect);
    let duration = doc.dance().duration_s;
    let axis = TimeAxis {
        left: rect.left() + NAME_W,
        zoom: state.zoom,
        scroll: state.scroll_s,
    };
    let visible = (axis.t(rect.left() + NAME_W), axis.t(rect.right()));
    let mut status = None;

    // Zoom (ctrl + wheel) about the pointer, scroll (wheel) in time.
    if response.hovered() {
        let (scroll, ctrl, pointer) = ui.input(|i| (i.smooth_scroll_delta, i.modifiers.command, i.pointer.hover_pos()));
        if ctrl && scroll.y != 0.0 {
            let at = pointer.map_or(visible.0, |p| axis.t(p.x));
            state.zoom = (state.zoom * (scroll.y * 0.004).exp()).clamp(2.0, 2_000.0);
            state.scroll_s = at - f64::from((pointer.map_or(axis.left, |p| p.x) - axis.left) / state.zoom);
        } else if scroll.x != 0.0 || (!ctrl && scroll.y != 0.0) {
            let d = if scroll.x != 0.0 { scroll.x } else { scroll.y };
            state.scroll_s -= f64::from(d / state.zoom);
        }
        state.scroll_s = state.scroll_s.clamp(-1.0, duration.max(1.0));
    }

    // Background, the dance's extent, beats and cycles.
    painter.rect_filled(rect, 0.0, egui::Color32::from_gray(22));
    let track_area = egui::Rect::from_min_max(egui::pos2(axis.left, rect.top()), rect.max);
    painter.rect_filled(
        egui::Rect::from_x_y_ranges(
            axis.x(0.0).max(axis.left)..=axis.x(duration).min(rect.right()),
            track_area.y_range(),
        ),
        0.0,
        egui::Color32::from_gray(30),
    );
    // What is drawn on the time line stays right of the names: a key
    // scrolled off the left is cut at the axis, never drawn over a name.
    let inside = painter.with_clip_rect(track_area);
    let lo = beats.partition_point(|b| *b < visible.0);
    let hi = beats.partition_point(|b| *b <= visible.1);
    let dense = (hi - lo) as f32 > track_area.width() / 4.0;
    for (i, &b) in beats[lo..hi].iter().enumerate() {
        if dense && (lo + i) % 4 != 0 {
            continue;
        }
        let x = axis.x(b);
        let strong = (lo + i) % 4 == 0;
        inside.line_segment(
            [egui::pos2(x, rect.top() + RULER_H * 0.5), egui::pos2(x, rect.bottom())],
            egui::Stroke::new(1.0, egui::Color32::from_gray(if strong { 56 } else { 40 })),
        );
    }
    if period_s > 0.0 {
        let first = (visible.0 / period_s).ceil().max(0.0) as i64;
        let last = (visible.1.min(duration) / period_s).floor() as i64;
        if last - first < 2_000 {
            for k in first..=last {
                let x = axis.x(k as f64 * period_s);
                inside.line_segment(
                    [egui::pos2(x, rect.top()), egui::pos2(x, rect.bottom())],
                    egui::Stroke::new(1.0, egui::Color32::from_rgb(60, 100, 140)),
                );
                inside.text(
                    egui::pos2(x + 2.0, rect.top() + 1.0),
                    egui::Align2::LEFT_TOP,
                    format!("{k}"),
                    egui::FontId::monospace(9.0),
                    egui::Color32::from_rgb(110, 150, 190),
                );
            }
        }
    }

    // Rows: part headers (click to fold) and joints with their keys.
    let mut y = rect.top() + RULER_H;
    let mut row_of_track: Vec<(usize, f32)> = Vec::new();
    let moving = match state.drag {
        Some(Drag::Keys { dt, .. }) => dt,
        _ => 0.0,
    };
    let pointer = response.interact_pointer_pos().or(response.hover_pos());
    let mut clicked_part = None;
    for row in &rows {
        let h = row_height(row);
        let row_rect = egui::Rect::from_min_size(egui::pos2(rect.left(), y), egui::vec2(rect.width(), h));
        match row {
            Row::Part(pi) => {
                painter.rect_filled(row_rect, 0.0, egui::Color32::from_gray(40));
                let mark = if state.folded[*pi] { "+" } else { "-" };
                painter.text(
                    egui::pos2(rect.left() + 4.0, y + h / 2.0),
                    egui::Align2::LEFT_CENTER,
                    format!("{mark} {}", PARTS[*pi].1),
                    egui::FontId::proportional(12.0),
                    egui::Color32::from_gray(220),
                );
                if response.clicked() && pointer.is_some_and(|p| row_rect.contains(p) && p.x < rect.left() + NAME_W) {
                    clicked_part = Some(*pi);
                }
            }
            Row::Joint(j) => {
                painter.text(
                    egui::pos2(rect.left() + 14.0, y + h / 2.0),
                    egui::Align2::LEFT_CENTER,
                    j.name(),
                    egui::FontId::proportional(11.0),
                    egui::Color32::from_gray(170),
                );
                painter.line_segment(
                    [egui::pos2(axis.left, y + h), egui::pos2(rect.right(), y + h)],
                    egui::Stroke::new(0.5, egui::Color32::from_gray(36)),
                );
                if let Some(ti) = doc.track_of(*j) {
                    row_of_track.push((ti, y + h / 2.0));
                    let keys = &doc.dance().tracks[ti].keys;
                    let a = keys.partition_point(|k| k.t < visible.0 - 1.0);
                    // Keys out of order (a file the validator flags) must not panic the view.
                    let b = keys.partition_point(|k| k.t <= visible.1 + 1.0).max(a);
                    for (ki, k) in keys[a..b].iter().enumerate() {
                        let r = KeyRef { track: ti, key: a + ki };
                        let selected = doc.selection().contains(&r);
                        let t = if selected { k.t + moving } else { k.t };
                        let fill = if selected {
                            egui::Color32::from_rgb(255, 200, 80)
                        } else {
                            egui::Color32::from_gray(200)
                        };
                        diamond(
                            &inside,
                            egui::pos2(axis.x(t), y + h / 2.0),
                            4.5,
                            fill,
                            egui::Stroke::new(1.0, egui::Color32::from_gray(10)),
                        );
                    }
                }
                // The validator's findings on this joint.
                for f in doc.findings().iter().filter(|f| f.track == j.name()) {
                    if let Some(t) = f.time_s {
                        let color = match f.severity {
                            Severity::Error => egui::Color32::from_rgb(230, 60, 50),
                            Severity::Warning => egui::Color32::from_rgb(235, 170, 40),
                        };
                        let x = axis.x(t);
                        inside.add(egui::Shape::convex_polygon(
                            vec![
                                egui::pos2(x - 4.0, y + h),
                                egui::pos2(x + 4.0, y + h),
                                egui::pos2(x, y + h - 6.0),
                            ],
                            color,
                            egui::Stroke::NONE,
                        ));
                    }
                }
            }
        }
        y += h;
    }
    if let Some(pi) = clicked_part {
        state.folded[pi] = !state.folded[pi];
    }
    painter.rect_filled(
        egui::Rect::from_min_max(rect.min, egui::pos2(rect.right(), rect.top() + RULER_H)),
        0.0,
        egui::Color32::from_gray(34),
    );

    // The key under the pointer.
    let key_at = |doc: &Document, p: egui::Pos2| -> Option<KeyRef> {
        let (ti, _) = row_of_track.iter().find(|(_, cy)| (p.y - cy).abs() <= ROW_H / 2.0)?;
        let keys = &doc.dance().tracks[*ti].keys;
        let t = axis.t(p.x);
        let i = keys.partition_point(|k| k.t < t);
        [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter(|&i| i < keys.len() && (axis.x(keys[i].t) - p.x).abs() <= HIT)
            .min_by(|&a, &b| (keys[a].t - t).abs().total_cmp(&(keys[b].t - t).abs()))
            .map(|key| KeyRef { track: *ti, key })
    };
    let modifiers = ui.input(|i| i.modifiers);
    let in_ruler = |p: egui::Pos2| p.y < rect.top() + RULER_H && p.x >= axis.left;

    if response.drag_started() {
        // Where the button went down, not where the drag was recognized.
        let origin = ui.input(|i| i.pointer.press_origin());
        if let Some(p) = origin.or(response.interact_pointer_pos()) {
            state.drag = if in_ruler(p) {
                Some(Drag::Playhead)
            } else if let Some(k) = key_at(doc, p) {
                if !doc.selection().contains(&k) {
                    doc.select([k]);
                }
                let grab_t = doc.key(k).map_or(0.0, |k| k.t);
                Some(Drag::Keys { grab_t, dt: 0.0 })
            } else if p.x >= axis.left {
                Some(Drag::Box { from: p })
            } else {
                None
            };
        }
    }
    if let (Some(drag), Some(p)) = (state.drag, response.interact_pointer_pos()) {
        match drag {
            Drag::Playhead => *playhead = on_frame(axis.t(p.x), duration),
            Drag::Keys { grab_t, .. } => {
                let mut to = axis.t(p.x).clamp(0.0, duration);
                if state.snap && !modifiers.alt {
                    to = snap(to, beats, &axis);
                }
                state.drag = Some(Drag::Keys {
                    grab_t,
                    dt: to - grab_t,
                });
            }
            Drag::Box { from } => {
                let r = egui::Rect::from_two_pos(from, p);
                painter.rect_stroke(
                    r,
                    0.0,
                    egui::Stroke::new(1.0, egui::Color32::from_rgb(120, 180, 255)),
                    egui::StrokeKind::Inside,
                );
            }
            _ => {}
        }
    }
    if response.drag_stopped() {
        match state.drag.take() {
            Some(Drag::Keys { dt, .. }) if dt != 0.0 => status = Some(doc.move_selected(dt, 0.0)),
            Some(Drag::Box { from }) => {
                if let Some(p) = response.interact_pointer_pos() {
                    let tracks: Vec<usize> = row_of_track
                        .iter()
                        .filter(|(_, cy)| *cy >= from.y.min(p.y) - ROW_H / 2.0 && *cy <= from.y.max(p.y) + ROW_H / 2.0)
                        .map(|(t, _)| *t)
                        .collect();
                    let keys = doc.keys_in(&tracks, axis.t(from.x), axis.t(p.x));
                    if modifiers.shift || modifiers.command {
                        doc.toggle(keys);
                    } else {
                        doc.select(keys);
                    }
                    status = Some(format!("{} keys selected", doc.selection().len()));
                }
            }
            _ => {}
        }
    }
    if response.clicked() && clicked_part.is_none() {
        if let Some(p) = response.interact_pointer_pos() {
            if in_ruler(p) {
                *playhead = on_frame(axis.t(p.x), duration);
            } else if let Some(k) = key_at(doc, p) {
                if modifiers.shift || modifiers.command {
                    doc.toggle([k]);
                } else {
                    doc.select([k]);
                }
                if let Some(key) = doc.key(k) {
                    *playhead = key.t;
                }
            } else if p.x >= axis.left {
                doc.select([]);
                *playhead = axis.t(p.x).clamp(0.0, duration);
            }
        }
    }

    // The playhead.
    let px = axis.x(*playhead);
    if px >= axis.left && px <= rect.right() {
        painter.line_segment(
            [egui::pos2(px, rect.top()), egui::pos2(px, rect.bottom())],
            egui::Stroke::new(1.5, egui::Color32::from_rgb(240, 80, 70)),
        );
    }
    painter.text(
        egui::pos2(rect.left() + 4.0, rect.top() + RULER_H / 2.0),
        egui::Align2::LEFT_CENTER,
        format!("{:.2} s", *playhead),
        egui::FontId::monospace(11.0),
        egui::Color32::from_gray(220),
    );
    status
}

/// The curve view: the curves of the joints that have selected keys (or of
/// `focus`), their keys and Bézier handles; drag a key up or down to change
/// its value, drag a handle to shape the curve.
pub fn curve_view(
    ui: &mut egui::Ui,
    doc: &mut Document,
    state: &mut TimelineState,
    sampler: &Sampler,
    playhead: f64,
    height: f32,
) -> Option<String> {
    let mut tracks: Vec<usize> = doc.selection().iter().map(|r| r.track).collect();
    tracks.dedup();
    tracks.truncate(6);
    let width = ui.available_width().max(200.0);
    let (rect, response) = ui.allocate_exact_size(egui::vec2(width, height), egui::Sense::click_and_drag());
    response.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Canvas, true, "curve view"));
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 0.0, egui::Color32::from_gray(18));
    let axis = TimeAxis {
        left: rect.left() + NAME_W,
        zoom: state.zoom,
        scroll: state.scroll_s,
    };
    if tracks.is_empty() {
        painter.text(
            rect.center(),
            egui::Align2::CENTER_CENTER,
            "select keys to see their curves",
            egui::FontId::proportional(13.0),
            egui::Color32::GRAY,
        );
        return None;
    }
    // One value scale for all the curves shown: the union of their joints' ranges.
    let joints: Vec<Joint> = tracks
        .iter()
        .filter_map(|t| Joint::from_name(&doc.dance().tracks[*t].joint))
        .collect();
    let vmin = joints.iter().map(|j| j.spec().min).fold(f64::INFINITY, f64::min);
    let vmax = joints.iter().map(|j| j.spec().max).fold(f64::NEG_INFINITY, f64::max);
    let (top, bottom) = (rect.top() + 8.0, rect.bottom() - 8.0);
    let vy = |v: f64| bottom - ((v - vmin) / (vmax - vmin).max(1e-9)) as f32 * (bottom - top);
    let yv = |y: f32| vmin + f64::from((bottom - y) / (bottom - top)) * (vmax - vmin);
    let zero = vy(0.0);
    if zero > top && zero < bottom {
        painter.line_segment(
            [egui::pos2(axis.left, zero), egui::pos2(rect.right(), zero)],
            egui::Stroke::new(0.5, egui::Color32::from_gray(60)),
        );
    }
    let colors = [
        egui::Color32::from_rgb(120, 200, 255),
        egui::Color32::from_rgb(255, 150, 90),
        egui::Color32::from_rgb(150, 230, 120),
        egui::Color32::from_rgb(230, 120, 220),
        egui::Color32::from_rgb(240, 220, 100),
        egui::Color32::from_rgb(200, 200, 200),
    ];
    let (t0, t1) = (
        axis.t(axis.left).max(0.0),
        axis.t(rect.right()).min(doc.dance().duration_s),
    );
    let dv_preview = match state.drag {
        Some(Drag::Value { dv }) => dv,
        _ => 0.0,
    };
    let mut handles_hit: Vec<(KeyRef, bool, egui::Pos2, (f64, f64))> = Vec::new();
    for (ci, (&ti, j)) in tracks.iter().zip(&joints).enumerate() {
        let color = colors[ci % colors.len()];
        painter.text(
            egui::pos2(rect.left() + 4.0, rect.top() + 8.0 + ci as f32 * 14.0),
            egui::Align2::LEFT_TOP,
            j.name(),
            egui::FontId::proportional(11.0),
            color,
        );
        // The curve, one sample per two points.
        let n = ((axis.x(t1) - axis.x(t0)) / 2.0).clamp(2.0, 4_000.0) as usize;
        let points: Vec<egui::Pos2> = (0..=n)
            .filter_map(|i| {
                let t = t0 + (t1 - t0) * i as f64 / n as f64;
                sampler.value(*j, t).map(|v| egui::pos2(axis.x(t), vy(v)))
            })
            .collect();
        painter.add(egui::Shape::line(points, egui::Stroke::new(1.5, color)));
        let keys = &doc.dance().tracks[ti].keys;
        let handles = resolved_handles(keys);
        for (ki, (k, (hl, hr))) in keys.iter().zip(handles).enumerate() {
            if k.t < t0 - 1.0 || k.t > t1 + 1.0 {
                continue;
            }
            let r = KeyRef { track: ti, key: ki };
            let selected = doc.selection().contains(&r);
            let v = if selected { k.v + dv_preview } else { k.v };
            let c = egui::pos2(axis.x(k.t), vy(v));
            if selected {
                for (right, h) in [(false, hl), (true, hr)] {
                    let hp = egui::pos2(axis.x(k.t + h.0), vy(v + h.1));
                    painter.line_segment([c, hp], egui::Stroke::new(1.0, egui::Color32::from_gray(150)));
                    painter.circle_filled(hp, 3.0, egui::Color32::from_gray(230));
                    handles_hit.push((r, right, hp, h));
                }
            }
            painter.circle_filled(
                c,
                if selected { 4.5 } else { 3.0 },
                if selected { egui::Color32::WHITE } else { color },
            );
        }
    }
    let px = axis.x(playhead);
    painter.line_segment(
        [egui::pos2(px, rect.top()), egui::pos2(px, rect.bottom())],
        egui::Stroke::new(1.0, egui::Color32::from_rgb(240, 80, 70)),
    );

    let mut status = None;
    if response.drag_started() {
        // Where the button went down, not where the drag was recognized.
        let origin = ui.input(|i| i.pointer.press_origin());
        if let Some(p) = origin.or(response.interact_pointer_pos()) {
            if let Some((key, right, _, at)) = handles_hit.iter().copied().find(|(_, _, hp, _)| hp.distance(p) <= HIT) {
                state.drag = Some(Drag::Handle { key, right, at });
            } else {
                let on_key = doc.selection().iter().any(|r| {
                    doc.key(*r)
                        .is_some_and(|k| egui::pos2(axis.x(k.t), vy(k.v)).distance(p) <= HIT)
                });
                state.drag = on_key.then_some(Drag::Value { dv: 0.0 });
            }
        }
    }
    if let (Some(drag), Some(p)) = (state.drag, response.interact_pointer_pos()) {
        match drag {
            Drag::Value { dv } => {
                let d = f64::from(-response.drag_delta().y / (bottom - top)) * (vmax - vmin);
                state.drag = Some(Drag::Value { dv: dv + d });
            }
            Drag::Handle { key, right, .. } => {
                if let Some(k) = doc.key(key).copied() {
                    let h = (axis.t(p.x) - k.t, yv(p.y) - k.v);
                    let c = egui::pos2(axis.x(k.t), vy(k.v));
                    let hp = egui::pos2(axis.x(k.t + h.0), vy(k.v + h.1));
                    painter.line_segment([c, hp], egui::Stroke::new(1.5, egui::Color32::from_rgb(255, 200, 80)));
                    state.drag = Some(Drag::Handle { key, right, at: h });
                }
            }
            _ => {}
        }
    }
    if response.drag_stopped() {
        match state.drag.take() {
            Some(Drag::Value { dv }) if dv != 0.0 => status = Some(doc.move_selected(0.0, dv)),
            Some(Drag::Handle { key, right, at }) => status = Some(doc.set_handle(key, right, at.0, at.1)),
            other => state.drag = other.filter(|d| matches!(d, Drag::Keys { .. } | Drag::Box { .. } | Drag::Playhead)),
        }
    }
    status
}
