//! The authoring views: the dope sheet (a ruler with times, numbered
//! cycles, bars and counts of eight; the music's outline; a row per joint,
//! grouped by body part, keys drawn by their interpolation; the playhead,
//! the beat grid with snapping, the validator's findings) and the curve
//! view of the selected joints with value and time axes, the joints'
//! limits as bands and the selected keys' Bézier handles. They draw a
//! [`Document`] and turn the pointer into its edits; a drag shows where the
//! keys go and makes one edit (one undo step) on release.

use crate::choreo::edit::{Document, KeyRef};
use crate::choreo::model::resolved_handles;
use crate::choreo::nao::{Joint, Part, ALL};
use crate::choreo::{Sampler, Severity, Tangent};
use crate::music::tempo::Mark;
use crate::music::wave::Outline;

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
/// Height of one of the ruler's four lanes (time, cycles, bars, counts).
const LANE_H: f32 = 11.0;
/// Height of the time ruler.
pub const RULER_H: f32 = 4.0 * LANE_H;
/// Height of the music's outline under the ruler.
pub const WAVE_H: f32 = 22.0;
/// Where the rows begin, below the ruler and the music.
pub const TRACKS_TOP: f32 = RULER_H + WAVE_H;
/// Width of the joint names.
pub const NAME_W: f32 = 112.0;
/// A key or a handle is hit within this many points.
const HIT: f32 = 5.0;
/// The narrowest and the widest zoom, points per second.
const ZOOM: (f32, f32) = (0.2, 2_000.0);
/// A time on the ruler, on the frame grid from 0 (Choregraphe's 25 a
/// second) and within the dance: a click at the left edge is 0, not a
/// fraction of a frame.
pub fn on_frame(t: f64, duration: f64) -> f64 {
    let f = super::author::FRAME_S;
    ((t / f).round() * f).clamp(0.0, duration)
}

/// A dragged key snaps to a beat within this many points.
const SNAP: f32 = 8.0;

/// What the time line is drawn against: the music's beats with their bars
/// and counts of eight, the oscillator's cycles, and the music's outline.
/// All in dance time.
#[derive(Debug, Clone, Copy, Default)]
pub struct Backdrop<'a> {
    /// The beats, each with its bar and count (dance time).
    pub marks: &'a [Mark],
    /// One cycle of the oscillator, s (0: none drawn).
    pub period_s: f64,
    /// The music's outline and the music time of the dance's time 0.
    pub music: Option<(&'a Outline, f64)>,
}

/// How joint values are shown and typed: the hands (0 to 1, open) are
/// always shown as they are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Units {
    /// Degrees.
    #[default]
    Degrees,
    /// Radians, as NAOqi takes them.
    Radians,
}

impl Units {
    fn angle(joint: Joint) -> bool {
        !matches!(joint, Joint::LHand | Joint::RHand)
    }

    /// `v` (as stored) in these units.
    pub fn shown(self, joint: Joint, v: f64) -> f64 {
        if self == Self::Degrees && Self::angle(joint) {
            v.to_degrees()
        } else {
            v
        }
    }

    /// A value typed in these units, as stored.
    pub fn stored(self, joint: Joint, shown: f64) -> f64 {
        if self == Self::Degrees && Self::angle(joint) {
            shown.to_radians()
        } else {
            shown
        }
    }

    /// The unit's mark after a value of `joint`.
    pub fn suffix(self, joint: Joint) -> &'static str {
        match (self, Self::angle(joint)) {
            (_, false) => "",
            (Self::Degrees, true) => "°",
            (Self::Radians, true) => " rad",
        }
    }
}

/// A change of view asked for by a key or a button; done at the next
/// frame, when the view's width is known.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ViewRequest {
    /// The whole dance.
    Fit,
    /// The selected keys.
    Selection,
    /// Zoom by this factor about the playhead.
    ZoomBy(f32),
}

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
    /// Keep the playhead in view while the preview runs.
    pub follow: bool,
    /// The preview moves the playhead (set by the studio each frame).
    pub running: bool,
    /// How values are shown and typed.
    pub units: Units,
    request: Option<ViewRequest>,
    drag: Option<Drag>,
}

impl Default for TimelineState {
    fn default() -> Self {
        Self {
            zoom: 60.0,
            scroll_s: 0.0,
            folded: [false; 5],
            snap: true,
            follow: true,
            running: false,
            units: Units::default(),
            request: None,
            drag: None,
        }
    }
}

impl TimelineState {
    /// Shows the whole dance at the next frame.
    pub fn fit(&mut self) {
        self.request = Some(ViewRequest::Fit);
    }

    /// Frames the selected keys at the next frame.
    pub fn frame_selection(&mut self) {
        self.request = Some(ViewRequest::Selection);
    }

    /// Zooms by `factor` about the playhead at the next frame.
    pub fn zoom_by(&mut self, factor: f32) {
        self.request = Some(ViewRequest::ZoomBy(factor));
    }

    /// Zooms by `factor`, keeping time `at` at screen offset `dx` from the
    /// axis.
    fn zoom_about(&mut self, factor: f32, at: f64, dx: f32) {
        self.zoom = (self.zoom * factor).clamp(ZOOM.0, ZOOM.1);
        self.scroll_s = at - f64::from(dx / self.zoom);
    }

    /// Shows `[t0, t1]` across `width` points, with a margin.
    fn show_span(&mut self, t0: f64, t1: f64, width: f32) {
        let margin = 16.0;
        let span = (t1 - t0).max(0.5);
        let mid = (t0 + t1) / 2.0;
        self.zoom = (((width - 2.0 * margin).max(20.0)) / span as f32).clamp(ZOOM.0, ZOOM.1);
        self.scroll_s = mid - f64::from(width / 2.0 / self.zoom);
    }

    /// Does what was asked for, with the time line `width` points wide.
    fn apply_request(&mut self, doc: &Document, playhead: f64, width: f32) {
        let duration = doc.dance().duration_s;
        match self.request.take() {
            Some(ViewRequest::Fit) => self.show_span(0.0, duration.max(0.5), width),
            Some(ViewRequest::Selection) => {
                let times: Vec<f64> = doc
                    .selection()
                    .iter()
                    .filter_map(|r| doc.key(*r))
                    .map(|k| k.t)
                    .collect();
                let lo = times.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = times.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                if lo <= hi {
                    self.show_span(lo, hi, width);
                }
            }
            Some(ViewRequest::ZoomBy(f)) => {
                let visible = (self.scroll_s, self.scroll_s + f64::from(width / self.zoom));
                let at = if playhead >= visible.0 && playhead <= visible.1 {
                    playhead
                } else {
                    (visible.0 + visible.1) / 2.0
                };
                let dx = ((at - self.scroll_s) as f32) * self.zoom;
                self.zoom_about(f, at, dx);
            }
            None => {}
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

/// The time labels' step: the shortest (in frames below a second) whose
/// labels stand `min_px` apart.
fn label_step(zoom: f32, min_px: f32) -> f64 {
    const STEPS: [f64; 16] = [
        0.04, 0.08, 0.2, 0.4, 1.0, 2.0, 5.0, 10.0, 15.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1_800.0, 3_600.0,
    ];
    STEPS
        .iter()
        .copied()
        .find(|s| *s as f32 * zoom >= min_px)
        .unwrap_or(3_600.0)
}

/// A time on the ruler: minutes, seconds, and the hundredths or tenths
/// the step needs (`0:12`, `2:29`, `0:12.40`).
pub fn time_label(t: f64, step: f64) -> String {
    let decimals: usize = if step < 0.1 {
        2
    } else if step < 1.0 {
        1
    } else {
        0
    };
    let t = if t.abs() < 1e-9 { 0.0 } else { t };
    let sign = if t < 0.0 { "-" } else { "" };
    let a = t.abs();
    let scale = 10f64.powi(decimals as i32);
    let a = (a * scale).round() / scale;
    let m = (a / 60.0).floor();
    let s = a - m * 60.0;
    match decimals {
        0 => format!("{sign}{m:.0}:{s:02.0}"),
        d => format!("{sign}{m:.0}:{s:0w$.d$}", w = d + 3),
    }
}

/// The key's mark, by how the curve leaves it: a diamond for Auto, a
/// circle for a Bézier handle, a triangle for Linear, a square for Constant.
fn key_mark(
    painter: &egui::Painter,
    c: egui::Pos2,
    r: f32,
    tangent: Tangent,
    fill: egui::Color32,
    stroke: egui::Stroke,
) {
    let p = |x: f32, y: f32| egui::pos2(c.x + x * r, c.y + y * r);
    match tangent {
        Tangent::Auto => {
            painter.add(egui::Shape::convex_polygon(
                vec![p(0.0, -1.0), p(1.0, 0.0), p(0.0, 1.0), p(-1.0, 0.0)],
                fill,
                stroke,
            ));
        }
        Tangent::Bezier(..) => {
            painter.circle(c, r * 0.85, fill, stroke);
        }
        Tangent::Linear => {
            painter.add(egui::Shape::convex_polygon(
                vec![p(0.0, -1.0), p(1.0, 0.8), p(-1.0, 0.8)],
                fill,
                stroke,
            ));
        }
        Tangent::Constant => {
            painter.add(egui::Shape::convex_polygon(
                vec![p(-0.8, -0.8), p(0.8, -0.8), p(0.8, 0.8), p(-0.8, 0.8)],
                fill,
                stroke,
            ));
        }
    }
}

/// What the key marks mean, for a tooltip.
pub const KEY_MARKS: &str = "◆ Auto   ● Bézier   ▲ Linear   ■ Constant (how the curve leaves the key)";

/// Snaps `t` to the nearest beat within [`SNAP`] points.
fn snap(t: f64, marks: &[Mark], axis: &TimeAxis) -> f64 {
    let i = marks.partition_point(|b| b.t < t);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|i| marks.get(i).map(|m| m.t))
        .filter(|b| (axis.x(*b) - axis.x(t)).abs() <= SNAP)
        .min_by(|a, b| (a - t).abs().total_cmp(&(b - t).abs()))
        .unwrap_or(t)
}

/// The ruler's four lanes (time, cycles, bars, counts of eight) over
/// `track` (the part right of the names), with the playhead's reading of
/// each in the name column.
fn ruler(
    painter: &egui::Painter,
    rect: egui::Rect,
    axis: &TimeAxis,
    backdrop: &Backdrop<'_>,
    playhead: f64,
    duration: f64,
) {
    let track = egui::Rect::from_min_max(
        egui::pos2(axis.left, rect.top()),
        egui::pos2(rect.right(), rect.top() + RULER_H),
    );
    painter.rect_filled(
        egui::Rect::from_min_max(rect.min, egui::pos2(rect.right(), rect.top() + RULER_H)),
        0.0,
        egui::Color32::from_gray(34),
    );
    let inside = painter.with_clip_rect(track);
    let lane = |i: f32| rect.top() + i * LANE_H;
    let small = egui::FontId::monospace(9.0);
    let (t0, t1) = (axis.t(track.left()), axis.t(track.right()));

    // Lane 0: times.
    let step = label_step(axis.zoom, 58.0);
    let minor = step / 5.0;
    let draw_minor = minor as f32 * axis.zoom >= 6.0;
    let first = (t0.max(0.0) / minor).floor() as i64;
    let last = (t1.min(duration) / minor).ceil() as i64;
    for i in first..=last.min(first + 5_000) {
        let t = i as f64 * minor;
        if t < 0.0 || t > duration + 1e-9 {
            continue;
        }
        let major = i % 5 == 0;
        if !major && !draw_minor {
            continue;
        }
        let x = axis.x(t);
        let h = if major { LANE_H } else { LANE_H * 0.4 };
        inside.line_segment(
            [egui::pos2(x, lane(1.0) - h), egui::pos2(x, lane(1.0))],
            egui::Stroke::new(1.0, egui::Color32::from_gray(if major { 150 } else { 80 })),
        );
        if major {
            inside.text(
                egui::pos2(x + 2.0, lane(0.0)),
                egui::Align2::LEFT_TOP,
                time_label(t, step),
                small.clone(),
                egui::Color32::from_gray(200),
            );
        }
    }

    // Lane 1: the oscillator's cycles, numbered from 0.
    let cycle_color = egui::Color32::from_rgb(110, 160, 210);
    if backdrop.period_s > 0.0 {
        let p = backdrop.period_s;
        let px = (p as f32 * axis.zoom).max(1e-3);
        let every = [1_i64, 2, 4, 8, 16, 32, 64, 128, 256, 512]
            .into_iter()
            .find(|n| *n as f32 * px >= 26.0)
            .unwrap_or(1_024);
        let first = ((t0.max(0.0) / p).floor() as i64).div_euclid(every) * every;
        let last = (t1.min(duration) / p).floor() as i64;
        for k in (first..=last).step_by(every as usize).take(2_000) {
            let x = axis.x(k as f64 * p);
            inside.line_segment(
                [egui::pos2(x, lane(1.0)), egui::pos2(x, lane(2.0))],
                egui::Stroke::new(1.0, cycle_color),
            );
            inside.text(
                egui::pos2(x + 2.0, lane(1.0)),
                egui::Align2::LEFT_TOP,
                format!("{k}"),
                small.clone(),
                cycle_color,
            );
        }
    }

    // Lanes 2 and 3: bars and counts of eight, as many as fit.
    let marks = backdrop.marks;
    let lo = marks.partition_point(|m| m.t < t0);
    let hi = marks.partition_point(|m| m.t <= t1);
    let shown = &marks[lo..hi.max(lo)];
    let beat_px = if marks.len() > 1 {
        ((marks[marks.len() - 1].t - marks[0].t) / (marks.len() - 1) as f64) as f32 * axis.zoom
    } else {
        f32::INFINITY
    };
    let bar_color = egui::Color32::from_rgb(230, 180, 90);
    let bar_px = beat_px * 4.0;
    let bar_every = [1_u32, 2, 4, 8, 16, 32, 64, 128]
        .into_iter()
        .find(|n| *n as f32 * bar_px >= 24.0)
        .unwrap_or(256);
    for m in shown {
        let x = axis.x(m.t);
        if m.downbeat && m.bar % bar_every == 0 {
            inside.line_segment(
                [egui::pos2(x, lane(2.0)), egui::pos2(x, lane(3.0))],
                egui::Stroke::new(1.0, bar_color),
            );
            inside.text(
                egui::pos2(x + 2.0, lane(2.0)),
                egui::Align2::LEFT_TOP,
                format!("{}", m.bar),
                small.clone(),
                bar_color,
            );
        }
        let count_shown = beat_px >= 11.0 || (m.count == 1 && beat_px * 8.0 >= 14.0);
        if count_shown {
            let strong = m.count == 1;
            inside.text(
                egui::pos2(x, lane(3.0)),
                egui::Align2::CENTER_TOP,
                format!("{}", m.count),
                small.clone(),
                egui::Color32::from_gray(if strong { 230 } else { 140 }),
            );
        }
    }

    // The name column: the playhead's reading on each lane.
    let names = painter.with_clip_rect(egui::Rect::from_min_max(
        rect.min,
        egui::pos2(axis.left - 2.0, rect.top() + RULER_H),
    ));
    let at = marks.partition_point(|m| m.t <= playhead + 1e-9);
    let mark = at.checked_sub(1).and_then(|i| marks.get(i));
    let cycle = (backdrop.period_s > 0.0).then(|| (playhead / backdrop.period_s).floor().max(0.0) as i64);
    let lines = [
        (format!("{} s", format_seconds(playhead)), egui::Color32::from_gray(230)),
        (cycle.map_or("cycle –".into(), |k| format!("cycle {k}")), cycle_color),
        (mark.map_or("bar –".into(), |m| format!("bar {}", m.bar)), bar_color),
        (
            mark.map_or("count –".into(), |m| format!("count {}", m.count)),
            egui::Color32::from_gray(170),
        ),
    ];
    for (i, (text, color)) in lines.into_iter().enumerate() {
        names.text(
            egui::pos2(rect.left() + 4.0, lane(i as f32)),
            egui::Align2::LEFT_TOP,
            text,
            egui::FontId::monospace(9.5),
            color,
        );
    }
}

/// Seconds with two decimals (the playhead's reading).
fn format_seconds(t: f64) -> String {
    format!("{t:.2}")
}

/// The music's outline between the ruler and the rows: the peak level of
/// every two points, mirrored about the strip's middle.
fn music_strip(painter: &egui::Painter, rect: egui::Rect, axis: &TimeAxis, backdrop: &Backdrop<'_>) {
    let strip = egui::Rect::from_min_max(
        egui::pos2(rect.left(), rect.top() + RULER_H),
        egui::pos2(rect.right(), rect.top() + TRACKS_TOP),
    );
    painter.rect_filled(strip, 0.0, egui::Color32::from_gray(26));
    let track = egui::Rect::from_min_max(egui::pos2(axis.left, strip.top()), strip.max);
    let Some((outline, offset)) = backdrop.music else {
        painter.text(
            egui::pos2(rect.left() + 4.0, strip.center().y),
            egui::Align2::LEFT_CENTER,
            "no music",
            egui::FontId::proportional(10.0),
            egui::Color32::from_gray(110),
        );
        return;
    };
    painter.text(
        egui::pos2(rect.left() + 4.0, strip.center().y),
        egui::Align2::LEFT_CENTER,
        "music",
        egui::FontId::proportional(10.0),
        egui::Color32::from_gray(170),
    );
    let inside = painter.with_clip_rect(track);
    let (mid, half) = (strip.center().y, WAVE_H / 2.0 - 2.0);
    let color = egui::Color32::from_rgb(90, 140, 120);
    let mut x = track.left();
    while x < track.right() {
        let (a, b) = (axis.t(x) + offset, axis.t(x + 2.0) + offset);
        let p = outline.peak(a, b).min(1.0);
        if p > 0.0 {
            let h = (p * half).max(0.5);
            inside.line_segment(
                [egui::pos2(x + 0.5, mid - h), egui::pos2(x + 0.5, mid + h)],
                egui::Stroke::new(1.5, color),
            );
        }
        x += 2.0;
    }
}

/// The dope sheet, drawn against `backdrop` (dance time); `playhead` is
/// moved by a click or a drag on the ruler. Returns a line for the status
/// bar when an edit was made.
pub fn dope_sheet(
    ui: &mut egui::Ui,
    doc: &mut Document,
    state: &mut TimelineState,
    playhead: &mut f64,
    backdrop: &Backdrop<'_>,
) -> Option<String> {
    let marks = backdrop.marks;
    let rows = rows(state);
    let height = TRACKS_TOP + rows.iter().map(row_height).sum::<f32>();
    let width = ui.available_width().max(200.0);
    let (rect, response) = ui.allocate_exact_size(egui::vec2(width, height), egui::Sense::click_and_drag());
    response.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Canvas, true, "dope sheet"));
    let painter = ui.painter_at(rect);
    let duration = doc.dance().duration_s;
    let track_w = (rect.width() - NAME_W).max(20.0);
    state.apply_request(doc, *playhead, track_w);
    // While the preview runs, the playhead stays in view: the view turns a
    // page when it nears the right edge (or jumps back with a loop).
    if state.follow && state.running {
        let span = f64::from(track_w / state.zoom);
        if *playhead < state.scroll_s || *playhead > state.scroll_s + span * 0.95 {
            state.scroll_s = *playhead - span * 0.05;
        }
    }
    let axis = TimeAxis {
        left: rect.left() + NAME_W,
        zoom: state.zoom,
        scroll: state.scroll_s,
    };
    let mut status = None;

    // Zoom (Ctrl + wheel, or a pinch: egui turns both into a zoom factor)
    // about the pointer; the wheel alone scrolls in time.
    if response.hovered() {
        let (scroll, zoom, pointer) = ui.input(|i| (i.smooth_scroll_delta, i.zoom_delta(), i.pointer.hover_pos()));
        if zoom != 1.0 {
            let x = pointer.map_or(axis.left, |p| p.x.max(axis.left));
            state.zoom_about(zoom, axis.t(x), x - axis.left);
        } else if scroll.x != 0.0 || scroll.y != 0.0 {
            let d = if scroll.x != 0.0 { scroll.x } else { scroll.y };
            state.scroll_s -= f64::from(d / state.zoom);
        }
    }
    state.scroll_s = state
        .scroll_s
        .clamp(-f64::from(track_w / state.zoom) * 0.5, duration.max(1.0));
    let axis = TimeAxis {
        left: rect.left() + NAME_W,
        zoom: state.zoom,
        scroll: state.scroll_s,
    };
    let visible = (axis.t(rect.left() + NAME_W), axis.t(rect.right()));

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
    let lo = marks.partition_point(|m| m.t < visible.0);
    let hi = marks.partition_point(|m| m.t <= visible.1).max(lo);
    let n = (hi - lo) as f32;
    let dense = n > track_area.width() / 4.0;
    let very_dense = n / 4.0 > track_area.width() / 4.0;
    let rows_top = rect.top() + TRACKS_TOP;
    for m in &marks[lo..hi] {
        if (dense && !m.downbeat) || very_dense {
            continue;
        }
        let x = axis.x(m.t);
        inside.line_segment(
            [egui::pos2(x, rows_top), egui::pos2(x, rect.bottom())],
            egui::Stroke::new(1.0, egui::Color32::from_gray(if m.downbeat { 56 } else { 40 })),
        );
    }
    let period_s = backdrop.period_s;
    if period_s > 0.0 {
        let first = (visible.0 / period_s).ceil().max(0.0) as i64;
        let last = (visible.1.min(duration) / period_s).floor() as i64;
        if last - first < 2_000 && period_s as f32 * axis.zoom >= 3.0 {
            for k in first..=last {
                let x = axis.x(k as f64 * period_s);
                inside.line_segment(
                    [egui::pos2(x, rows_top), egui::pos2(x, rect.bottom())],
                    egui::Stroke::new(1.0, egui::Color32::from_rgb(60, 100, 140)),
                );
            }
        }
    }

    // Rows: part headers (click to fold) and joints with their keys.
    let mut y = rows_top;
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
                        key_mark(
                            &inside,
                            egui::pos2(axis.x(t), y + h / 2.0),
                            4.5,
                            k.right,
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
    ruler(&painter, rect, &axis, backdrop, *playhead, duration);
    music_strip(&painter, rect, &axis, backdrop);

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
    // The ruler and the music's strip move the playhead.
    let in_ruler = |p: egui::Pos2| p.y < rows_top && p.x >= axis.left;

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
            // Only when the pointer moves: a still pointer leaves a running
            // preview (and its music) alone.
            Drag::Playhead if response.drag_delta().x != 0.0 || response.drag_started() => {
                *playhead = on_frame(axis.t(p.x), duration);
            }
            Drag::Keys { grab_t, .. } => {
                let mut to = axis.t(p.x).clamp(0.0, duration);
                if state.snap && !modifiers.alt {
                    to = snap(to, marks, &axis);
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
    status
}

/// A value axis's step in the shown units: the smallest of 1, 2, 5 × 10ⁿ
/// whose ticks stand `min_px` apart over `range` shown across `px` points.
fn value_step(range: f64, px: f32, min_px: f32) -> f64 {
    let per = range / f64::from(px.max(1.0)) * f64::from(min_px);
    let mut step = 10f64.powf(per.max(1e-9).log10().floor());
    for m in [1.0, 2.0, 5.0, 10.0] {
        if step * m >= per {
            step *= m;
            break;
        }
    }
    step
}

/// The curve view: the curves of the joints that have selected keys, with
/// a value axis (in `state.units`) and a time axis, each joint's limits as
/// bands, their keys, and the selected keys' Bézier handles; drag a key up
/// or down to change its value, drag a handle to shape the curve.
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
    let plot = egui::Rect::from_min_max(egui::pos2(axis.left, rect.top()), rect.max);
    // Curves, keys and handles stay right of the names and the value axis.
    let inside = painter.with_clip_rect(plot);
    // One value scale for all the curves shown: the union of their joints'
    // ranges, with a margin so that the limits show as bands.
    let joints: Vec<Joint> = tracks
        .iter()
        .filter_map(|t| Joint::from_name(&doc.dance().tracks[*t].joint))
        .collect();
    let lo = joints.iter().map(|j| j.spec().min).fold(f64::INFINITY, f64::min);
    let hi = joints.iter().map(|j| j.spec().max).fold(f64::NEG_INFINITY, f64::max);
    let margin = (hi - lo).max(1e-3) * 0.08;
    let (vmin, vmax) = (lo - margin, hi + margin);
    let time_lane = 12.0;
    let (top, bottom) = (rect.top() + 6.0, rect.bottom() - time_lane);
    let vy = |v: f64| bottom - ((v - vmin) / (vmax - vmin).max(1e-9)) as f32 * (bottom - top);
    let yv = |y: f32| vmin + f64::from((bottom - y) / (bottom - top)) * (vmax - vmin);
    let colors = [
        egui::Color32::from_rgb(120, 200, 255),
        egui::Color32::from_rgb(255, 150, 90),
        egui::Color32::from_rgb(150, 230, 120),
        egui::Color32::from_rgb(230, 120, 220),
        egui::Color32::from_rgb(240, 220, 100),
        egui::Color32::from_rgb(200, 200, 200),
    ];

    // The limits: beyond a joint's range is shaded in its colour.
    for (ci, j) in joints.iter().enumerate() {
        let c = colors[ci % colors.len()];
        let band = egui::Color32::from_rgba_unmultiplied(c.r(), c.g(), c.b(), 22);
        let (ymax, ymin) = (vy(j.spec().max), vy(j.spec().min));
        inside.rect_filled(
            egui::Rect::from_x_y_ranges(plot.x_range(), rect.top()..=ymax),
            0.0,
            band,
        );
        inside.rect_filled(egui::Rect::from_x_y_ranges(plot.x_range(), ymin..=bottom), 0.0, band);
        for y in [ymax, ymin] {
            inside.line_segment(
                [egui::pos2(plot.left(), y), egui::pos2(plot.right(), y)],
                egui::Stroke::new(0.5, egui::Color32::from_rgba_unmultiplied(c.r(), c.g(), c.b(), 120)),
            );
        }
    }

    // The value axis, in the chosen units (a hand's 0..1 as it is).
    let units = state.units;
    let all_hands = joints.iter().all(|j| !Units::angle(*j));
    let shown = |v: f64| if all_hands { v } else { units.shown(Joint::HeadYaw, v) };
    let (s_lo, s_hi) = (shown(vmin), shown(vmax));
    let step = value_step(s_hi - s_lo, bottom - top, 22.0);
    let suffix = if all_hands { "" } else { units.suffix(Joint::HeadYaw) };
    let mut k = (s_lo / step).ceil() as i64;
    while (k as f64) * step <= s_hi && k < i64::from(i32::MAX) {
        let sv = k as f64 * step;
        let v = if all_hands {
            sv
        } else {
            units.stored(Joint::HeadYaw, sv)
        };
        let y = vy(v);
        let zero = k == 0;
        inside.line_segment(
            [egui::pos2(plot.left(), y), egui::pos2(plot.right(), y)],
            egui::Stroke::new(0.5, egui::Color32::from_gray(if zero { 70 } else { 38 })),
        );
        let decimals = if step >= 1.0 {
            0
        } else {
            (-step.log10().floor()) as usize
        };
        painter.text(
            egui::pos2(axis.left - 3.0, y),
            egui::Align2::RIGHT_CENTER,
            format!("{sv:.decimals$}{suffix}"),
            egui::FontId::monospace(9.0),
            egui::Color32::from_gray(150),
        );
        k += 1;
    }

    // The time axis along the bottom.
    let tstep = label_step(axis.zoom, 58.0);
    let (t0v, t1v) = (axis.t(plot.left()), axis.t(plot.right()));
    let mut i = (t0v.max(0.0) / tstep).ceil() as i64;
    while (i as f64) * tstep <= t1v.min(doc.dance().duration_s) + 1e-9 && i < 100_000 {
        let t = i as f64 * tstep;
        let x = axis.x(t);
        inside.line_segment(
            [egui::pos2(x, bottom), egui::pos2(x, bottom + 3.0)],
            egui::Stroke::new(1.0, egui::Color32::from_gray(120)),
        );
        inside.text(
            egui::pos2(x + 2.0, bottom + 1.0),
            egui::Align2::LEFT_TOP,
            time_label(t, tstep),
            egui::FontId::monospace(9.0),
            egui::Color32::from_gray(150),
        );
        i += 1;
    }

    let (t0, t1) = (
        axis.t(axis.left).max(0.0),
        axis.t(rect.right()).min(doc.dance().duration_s),
    );
    let dv_preview = match state.drag {
        Some(Drag::Value { dv }) => dv,
        _ => 0.0,
    };
    // What a press can grab: the selected keys and their handles.
    let mut grips: Vec<(egui::Pos2, Grip)> = Vec::new();
    for (ci, (&ti, j)) in tracks.iter().zip(&joints).enumerate() {
        let color = colors[ci % colors.len()];
        painter.text(
            egui::pos2(rect.left() + 4.0, rect.top() + 6.0 + ci as f32 * 14.0),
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
        inside.add(egui::Shape::line(points, egui::Stroke::new(1.5, color)));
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
                grips.push((c, Grip::Key));
                for (right, h, side) in [(false, hl, k.left), (true, hr, k.right)] {
                    let mut hp = egui::pos2(axis.x(k.t + h.0), vy(v + h.1));
                    let explicit = matches!(side, Tangent::Bezier(..));
                    // A side with no handle (Linear, Constant, an end key's
                    // outer side) shows none; an explicit handle shorter
                    // than a grip is drawn a grip long, so it can always be
                    // grabbed again, never over its key.
                    let len = hp.distance(c);
                    if len < HIT + 2.0 {
                        if !explicit {
                            continue;
                        }
                        let dir = if len > 1e-3 {
                            (hp - c) / len
                        } else {
                            egui::vec2(if right { 1.0 } else { -1.0 }, 0.0)
                        };
                        hp = c + dir * (HIT + 2.0);
                    }
                    inside.line_segment([c, hp], egui::Stroke::new(1.0, egui::Color32::from_gray(150)));
                    inside.circle_filled(hp, 3.0, egui::Color32::from_gray(230));
                    grips.push((hp, Grip::Handle { key: r, right, at: h }));
                }
            }
            key_mark(
                &inside,
                c,
                if selected { 4.5 } else { 3.5 },
                k.right,
                if selected { egui::Color32::WHITE } else { color },
                egui::Stroke::new(1.0, egui::Color32::from_gray(10)),
            );
        }
    }
    let px = axis.x(playhead);
    inside.line_segment(
        [egui::pos2(px, rect.top()), egui::pos2(px, rect.bottom())],
        egui::Stroke::new(1.0, egui::Color32::from_rgb(240, 80, 70)),
    );

    let mut status = None;
    if response.drag_started() {
        // Where the button went down, not where the drag was recognized;
        // the nearest grip wins (a key over its own short handle).
        let origin = ui.input(|i| i.pointer.press_origin());
        if let Some(p) = origin.or(response.interact_pointer_pos()) {
            let nearest = grips
                .iter()
                .filter(|(at, _)| at.distance(p) <= HIT)
                .min_by(|a, b| a.0.distance(p).total_cmp(&b.0.distance(p)))
                .map(|(_, g)| *g);
            state.drag = match nearest {
                Some(Grip::Handle { key, right, at }) => Some(Drag::Handle { key, right, at }),
                Some(Grip::Key) => Some(Drag::Value { dv: 0.0 }),
                None => None,
            };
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
                    inside.line_segment([c, hp], egui::Stroke::new(1.5, egui::Color32::from_rgb(255, 200, 80)));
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

/// What a press in the curve view can grab.
#[derive(Debug, Clone, Copy)]
enum Grip {
    /// A selected key (its value).
    Key,
    /// A selected key's handle.
    Handle { key: KeyRef, right: bool, at: (f64, f64) },
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The ruler's labels: minutes and seconds, with the decimals the step
    /// needs, and steps that keep labels apart on the frame grid.
    #[test]
    fn ruler_labels_read_as_minutes_seconds_and_frames() {
        assert_eq!(time_label(0.0, 1.0), "0:00");
        assert_eq!(time_label(12.0, 2.0), "0:12");
        assert_eq!(time_label(149.0, 10.0), "2:29");
        assert_eq!(time_label(12.4, 0.2), "0:12.4");
        assert_eq!(time_label(12.44, 0.04), "0:12.44");
        assert_eq!(time_label(59.999, 1.0), "1:00");
        assert_eq!(label_step(60.0, 58.0), 1.0);
        assert_eq!(label_step(9.5, 58.0), 10.0);
        assert_eq!(label_step(2_000.0, 58.0), 0.04);
        // Every step under a second is whole frames (1/25 s).
        for zoom in [200.0, 400.0, 800.0, 1_500.0] {
            let s = label_step(zoom, 58.0);
            let frames = s * 25.0;
            assert!((frames - frames.round()).abs() < 1e-9, "{s}");
        }
    }

    /// Value ticks: 1, 2 or 5 × 10ⁿ, at least the spacing asked for.
    #[test]
    fn value_ticks_are_round_and_spaced() {
        assert_eq!(value_step(240.0, 200.0, 22.0), 50.0);
        assert_eq!(value_step(4.17, 200.0, 22.0), 0.5);
        assert_eq!(value_step(1.0, 200.0, 22.0), 0.2);
        let s = value_step(119.5, 300.0, 22.0);
        assert!(s * 300.0 / 119.5 >= 22.0);
    }

    /// Degrees for angles, the hands as they are, and back exactly.
    #[test]
    fn units_convert_angles_and_leave_hands() {
        let d = Units::Degrees;
        assert!((d.shown(Joint::HeadYaw, std::f64::consts::FRAC_PI_2) - 90.0).abs() < 1e-12);
        assert!((d.stored(Joint::HeadYaw, 90.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(d.shown(Joint::LHand, 0.6), 0.6);
        assert_eq!(d.suffix(Joint::RHand), "");
        assert_eq!(Units::Radians.shown(Joint::HeadYaw, 0.3), 0.3);
    }
}
