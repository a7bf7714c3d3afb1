//! The music transport: playback, its clock, the beat grid and the panel
//! that drives them (play, pause, seek, loop, output latency).

use std::sync::{mpsc, Arc};

use crate::choreo::{self, BeatGrid};
use crate::music::grid;
use crate::music::playback::{MusicClock as _, Pcm, Playback, PlaybackOptions, Transport};
use crate::music::tempo::{self, Analysis};
use crate::music::wave::Outline;

/// Where the beat grid comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum Beats {
    /// The dance gives the tempo: beats from its offset at 60/BPM.
    Dance {
        /// Beats per minute.
        bpm: f64,
        /// The music time of the dance's time 0, s.
        offset_s: f64,
    },
    /// Found in the music by [`tempo::analyze`].
    Detected(Analysis),
    /// Corrected by hand and saved with the dance.
    Corrected(BeatGrid),
    /// The analysis runs.
    Finding,
    /// No tempo: the dance has none and the music has no beat to find.
    Unknown,
}

impl Beats {
    /// The grid up to `duration_s`: each beat with its bar and count of
    /// eight. A dance's tempo has no bars of its own: every fourth beat
    /// from its offset starts one.
    pub fn marks(&self, duration_s: f64) -> Vec<tempo::Mark> {
        match self {
            Self::Detected(a) => tempo::marks(&a.beats, &a.downbeats),
            Self::Corrected(g) => tempo::marks(&g.beats, &g.downbeats),
            _ => {
                let beats = self.times(duration_s);
                let downbeats: Vec<f64> = match self {
                    Self::Dance { bpm, offset_s } if *bpm > 0.0 => {
                        let bar = 4.0 * 60.0 / bpm;
                        beats
                            .iter()
                            .copied()
                            .filter(|t| (((t - offset_s) / bar).round() * bar - (t - offset_s)).abs() < 1e-6)
                            .collect()
                    }
                    _ => Vec::new(),
                };
                tempo::marks(&beats, &downbeats)
            }
        }
    }

    /// Beat times in the music, s, up to `duration_s`.
    pub fn times(&self, duration_s: f64) -> Vec<f64> {
        match self {
            Self::Dance { bpm, offset_s } if *bpm > 0.0 => {
                let step = 60.0 / bpm;
                let first = offset_s - (offset_s / step).floor() * step;
                let n = ((duration_s - first) / step).floor().max(-1.0) as i64 + 1;
                (0..n.clamp(0, 100_000)).map(|k| first + k as f64 * step).collect()
            }
            Self::Detected(a) => a.beats.clone(),
            Self::Corrected(g) => g.beats.clone(),
            _ => Vec::new(),
        }
    }

    /// The grid to correct: the corrected one, the analysis's, or the
    /// dance tempo's over `duration_s`.
    pub fn grid(&self, duration_s: f64) -> Option<BeatGrid> {
        match self {
            Self::Corrected(g) => Some(g.clone()),
            Self::Detected(a) => Some(grid::from_analysis(a)),
            Self::Dance { .. } => {
                let marks = self.marks(duration_s);
                Some(BeatGrid {
                    beats: marks.iter().map(|m| m.t).collect(),
                    downbeats: marks.iter().filter(|m| m.downbeat).map(|m| m.t).collect(),
                })
            }
            _ => None,
        }
    }

    /// Words for the panel.
    pub fn describe(&self) -> String {
        match self {
            Self::Dance { bpm, .. } => format!("beats: {bpm:.1} BPM from the dance"),
            Self::Detected(a) => {
                let (lo, hi) = a.tempo_range();
                if hi - lo > 0.04 * a.bpm {
                    format!(
                        "beats: {:.1} BPM ({lo:.0}–{hi:.0}) in {}/4, found in the music",
                        a.bpm, a.meter
                    )
                } else {
                    format!("beats: {:.1} BPM in {}/4, found in the music", a.bpm, a.meter)
                }
            }
            Self::Corrected(g) => format!("beats: corrected by hand, bars of {}", grid::meter(g)),
            Self::Finding => "beats: finding the tempo…".into(),
            Self::Unknown => "beats: no tempo".into(),
        }
    }
}

/// The music of the studio.
pub struct Music {
    playback: Playback,
    /// What is playing, for the panel.
    pub label: String,
    beats: Beats,
    finding: Option<mpsc::Receiver<Option<Analysis>>>,
    /// The music's outline (its peak levels).
    outline: Outline,
    /// The grid before a hand correction (to go back to).
    uncorrected: Option<Beats>,
    /// Music times of the taps so far (a new run after a pause of 3 s).
    taps: Vec<f64>,
    /// The beat a shift-drag on the strip holds.
    held: Option<usize>,
}

/// A correction of the beat grid made in the transport panel, for the
/// dance's music section.
#[derive(Debug, Clone, PartialEq)]
pub enum GridEdit {
    /// The corrected grid, and what was done.
    Set(BeatGrid, String),
    /// Back to the analysis.
    Clear,
}

/// The beats of `pcm` for the dance's music section: its own tempo when it
/// gives one, else found in the music (on a thread of its own: `Finding`
/// with the answer to come).
fn beats_of(pcm: &Pcm, dance: Option<&choreo::Music>) -> (Beats, Option<mpsc::Receiver<Option<Analysis>>>) {
    match dance.and_then(|m| m.bpm.map(|bpm| (bpm, m.offset_s))) {
        Some((bpm, offset_s)) if bpm.is_finite() && bpm > 0.0 => (Beats::Dance { bpm, offset_s }, None),
        _ => {
            let (tx, rx) = mpsc::channel();
            let (mono, rate) = (pcm.to_mono(), pcm.rate());
            let spawned = std::thread::Builder::new().name("chorus-tempo".into()).spawn(move || {
                let _ = tx.send(tempo::analyze(&mono, rate));
            });
            match spawned {
                Ok(_) => (Beats::Finding, Some(rx)),
                Err(e) => {
                    tracing::warn!("cannot start the tempo analysis: {e}");
                    (Beats::Unknown, None)
                }
            }
        }
    }
}

impl Music {
    /// The dance's tempo or offset changed (the dance dialog): the beats
    /// from its tempo, or found in the music when it gives none; a grid
    /// corrected by hand stays over them.
    pub fn retempo(&mut self, dance: Option<&choreo::Music>) {
        let (beats, finding) = beats_of(self.transport().pcm(), dance);
        self.finding = finding;
        match dance.and_then(|m| m.grid.clone()) {
            Some(g) => {
                self.beats = Beats::Corrected(g);
                self.uncorrected = Some(beats);
            }
            None => {
                self.beats = beats;
                self.uncorrected = None;
            }
        }
    }

    /// Opens `pcm` for playback. The beat grid comes from the dance's tempo
    /// when it has one, else from the music (found on a thread of its own).
    pub fn open(pcm: Pcm, label: String, dance: Option<&choreo::Music>, options: &PlaybackOptions) -> Self {
        let corrected = dance.and_then(|m| m.grid.clone());
        let (beats, finding) = beats_of(&pcm, dance);
        let outline = Outline::new(pcm.samples(), pcm.rate(), pcm.channels());
        // A grid corrected by hand shows; what it corrects (the dance's
        // tempo, or the analysis when it comes) is kept for a reset.
        let (beats, uncorrected) = match corrected {
            Some(g) => (Beats::Corrected(g), Some(beats)),
            None => (beats, None),
        };
        Self {
            playback: Playback::open(pcm, options),
            label,
            beats,
            finding,
            outline,
            uncorrected,
            taps: Vec::new(),
            held: None,
        }
    }

    /// The music's outline, for the time line.
    pub fn outline(&self) -> &Outline {
        &self.outline
    }

    /// The transport.
    pub fn transport(&self) -> &Arc<Transport> {
        self.playback.transport()
    }

    /// Sounds the operator's alarm where there is a sound device (true).
    pub fn chime(&self) -> bool {
        self.playback.chime()
    }

    /// The beat grid (after the analysis, when one ran).
    pub fn beats(&mut self) -> &Beats {
        if let Some(rx) = &self.finding {
            let found = match rx.try_recv() {
                Ok(found) => Some(found.map_or(Beats::Unknown, Beats::Detected)),
                Err(mpsc::TryRecvError::Disconnected) => Some(Beats::Unknown),
                Err(mpsc::TryRecvError::Empty) => None,
            };
            if let Some(found) = found {
                self.finding = None;
                // Under a hand correction the analysis is what a reset
                // goes back to.
                if matches!(self.beats, Beats::Corrected(_)) {
                    self.uncorrected = Some(found);
                } else {
                    self.beats = found;
                }
            }
        }
        &self.beats
    }

    /// Follows the dance's music section: its corrected grid when it has
    /// one (after an edit, an undo or a redo), else the grid from before.
    pub fn follow(&mut self, music: Option<&choreo::Music>) {
        match music.and_then(|m| m.grid.clone()) {
            Some(g) => {
                if self.beats != Beats::Corrected(g.clone()) {
                    if !matches!(self.beats, Beats::Corrected(_)) {
                        self.uncorrected = Some(self.beats.clone());
                    }
                    self.beats = Beats::Corrected(g);
                }
            }
            None => {
                if matches!(self.beats, Beats::Corrected(_)) {
                    let back = match &self.finding {
                        Some(_) => Beats::Finding,
                        None => Beats::Unknown,
                    };
                    self.beats = self.uncorrected.take().unwrap_or(back);
                }
            }
        }
    }

    /// The grid tools: tap the tempo, set the meter, put bar 1 at the
    /// playhead, halve or double the tempo, go back to the analysis. A
    /// correction to save with the dance, if one was made.
    fn grid_tools(&mut self, ui: &mut egui::Ui, position: f64, duration: f64) -> Option<GridEdit> {
        let current = self.beats().grid(duration)?;
        let mut edit = None;
        ui.horizontal(|ui| {
            ui.label("grid");
            let tap = ui
                .button("Tap")
                .on_hover_text("Tap along with the music, once a beat, the first tap on bar 1 (four taps or more)");
            if tap.clicked() {
                if self.taps.last().is_some_and(|t| position - t > 3.0 || position <= *t) {
                    self.taps.clear();
                }
                self.taps.push(position);
                if let Some(g) = grid::tapped(&self.taps, duration, grid::meter(&current)) {
                    let bpm = 60.0 / (g.beats[1] - g.beats[0]);
                    edit = Some(GridEdit::Set(
                        g,
                        format!("tempo tapped: {bpm:.1} BPM ({} taps)", self.taps.len()),
                    ));
                }
            }
            let mut meter = grid::meter(&current);
            let m = ui
                .add(egui::DragValue::new(&mut meter).range(1..=12).prefix("bars of "))
                .on_hover_text("Beats a bar; bar 1 stays where it is");
            if m.changed() {
                edit = Some(GridEdit::Set(
                    grid::with_meter(&current, meter),
                    format!("bars of {meter}"),
                ));
            }
            if ui
                .button("Bar 1 here")
                .on_hover_text("The beat nearest the playhead starts a bar")
                .clicked()
            {
                let g = grid::bar_starts_at(&current, position, meter);
                edit = Some(GridEdit::Set(g, format!("bar 1 at {position:.2} s")));
            }
            let with_bpm = |what: &str, g: &BeatGrid| match grid::beat_s(g) {
                Some(s) => format!("{what}: {:.1} BPM", 60.0 / s),
                None => what.to_string(),
            };
            if ui
                .button("½ tempo")
                .on_hover_text("Every other beat is the beat (eighths were taken for it): the beat nearest the playhead stays, the bars re-fit from bar 1")
                .clicked()
            {
                let g = grid::halved(&current, position, meter);
                let what = with_bpm("tempo halved", &g);
                edit = Some(GridEdit::Set(g, what));
            }
            if ui
                .button("2× tempo")
                .on_hover_text("A beat between each two (half notes were taken for the beat): the bars re-fit from bar 1")
                .clicked()
            {
                let g = grid::doubled(&current, meter);
                let what = with_bpm("tempo doubled", &g);
                edit = Some(GridEdit::Set(g, what));
            }
            let corrected = matches!(self.beats, Beats::Corrected(_));
            if ui
                .add_enabled(corrected, egui::Button::new("Reset grid"))
                .on_hover_text("Back to the grid found in the music")
                .clicked()
            {
                edit = Some(GridEdit::Clear);
            }
            ui.weak("shift-drag a beat on the strip to move it");
        });
        edit
    }

    /// The transport panel: a line for the status bar when the user did
    /// something, and (with `edit_grid`, the author's panel) a correction
    /// of the beat grid to save with the dance.
    pub fn ui(&mut self, ui: &mut egui::Ui, period_s: f64, edit_grid: bool) -> (Option<String>, Option<GridEdit>) {
        let transport = self.transport().clone();
        let reading = transport.reading();
        let duration = transport.duration_s();
        let mut status = None;
        ui.horizontal(|ui| {
            let play = if reading.playing { "Pause" } else { "Play" };
            if ui
                .button(play)
                .on_hover_text("Play or pause the music (the leader)")
                .clicked()
            {
                transport.toggle();
                status = Some(
                    if reading.playing {
                        "music paused"
                    } else {
                        "music playing"
                    }
                    .to_string(),
                );
            }
            let mut looping = transport.is_looping();
            if ui.checkbox(&mut looping, "Loop").changed() {
                transport.set_looping(looping);
            }
            ui.separator();
            let cycle = (reading.position_s / period_s).floor();
            let turn = reading.position_s / period_s - cycle;
            ui.monospace(format!(
                "{:6.2} / {duration:.2} s   cycle {cycle:.0}   φ {:.2} turn",
                reading.position_s, turn
            ));
            ui.separator();
            let mut latency_ms = transport.latency_s() * 1000.0;
            let drag = egui::DragValue::new(&mut latency_ms)
                .range(0.0..=500.0)
                .speed(1.0)
                .suffix(" ms");
            ui.label("output latency");
            if ui
                .add(drag)
                .on_hover_text("Time from a sample leaving the studio to the speaker")
                .changed()
            {
                transport.set_latency_s(latency_ms / 1000.0);
            }
            ui.separator();
            match self.playback.no_device_reason() {
                Some(why) => {
                    ui.colored_label(egui::Color32::from_rgb(230, 170, 60), "no audio device")
                        .on_hover_text(format!("{why}: the music keeps time on a silent clock"));
                }
                None => {
                    ui.label("sound device");
                }
            }
            ui.separator();
            ui.label(&self.label);
            ui.separator();
            let beats = self.beats().describe();
            ui.label(beats);
        });
        let mut edit = if edit_grid {
            self.grid_tools(ui, reading.position_s, duration)
        } else {
            None
        };
        let marks = self.beats().marks(duration);
        let held = if edit_grid { Some(&mut self.held) } else { None };
        match strip(ui, &marks, &self.outline, duration, period_s, reading.position_s, held) {
            Some(StripAction::Seek(to)) => {
                transport.seek(to);
                status = Some(format!("seek to {to:.2} s"));
            }
            Some(StripAction::MoveBeat(i, to)) if edit_grid => {
                if let Some(g) = self.beats().grid(duration) {
                    edit = Some(GridEdit::Set(
                        grid::moved(&g, i, to),
                        format!("beat {} moved to {to:.3} s", i + 1),
                    ));
                }
            }
            _ => {}
        }
        (status, edit)
    }
}

/// The track as a strip over its waveform: beats, downbeats with their bar
/// numbers, counts of eight where there is room, cycle boundaries and the
/// playhead; a click or a drag seeks. Returns where to seek.
/// What a click or a drag on the strip asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
enum StripAction {
    Seek(f64),
    /// Beat `index` moved to the time (a shift-drag released).
    MoveBeat(usize, f64),
}

fn strip(
    ui: &mut egui::Ui,
    marks: &[tempo::Mark],
    outline: &Outline,
    duration: f64,
    period_s: f64,
    position: f64,
    held: Option<&mut Option<usize>>,
) -> Option<StripAction> {
    let size = egui::vec2(ui.available_width().max(100.0), 46.0);
    let (rect, response) = ui.allocate_exact_size(size, egui::Sense::click_and_drag());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, egui::Color32::from_gray(28));
    if !(duration > 0.0) {
        return None;
    }
    let x = |t: f64| rect.left() + (t / duration).clamp(0.0, 1.0) as f32 * rect.width();
    // The waveform: the peak of each pixel column, mirrored about the middle.
    let mid = rect.center().y;
    let columns = rect.width().max(1.0) as usize;
    for c in 0..columns {
        let (t0, t1) = (
            c as f64 / columns as f64 * duration,
            (c + 1) as f64 / columns as f64 * duration,
        );
        let h = outline.peak(t0, t1).min(1.0) * (rect.height() * 0.45);
        if h > 0.0 {
            let xx = rect.left() + c as f32 + 0.5;
            painter.line_segment(
                [egui::pos2(xx, mid - h), egui::pos2(xx, mid + h)],
                egui::Stroke::new(1.0, egui::Color32::from_rgb(52, 64, 58)),
            );
        }
    }
    let cycles = (duration / period_s).floor() as i64;
    if period_s > 0.0 && cycles < 2_000 {
        for k in 0..=cycles {
            let xx = x(k as f64 * period_s);
            painter.line_segment(
                [egui::pos2(xx, rect.top()), egui::pos2(xx, rect.bottom())],
                egui::Stroke::new(1.0, egui::Color32::from_rgb(70, 110, 150)),
            );
        }
    }
    if marks.len() < 20_000 {
        let spacing = if marks.len() > 1 {
            rect.width() / marks.len() as f32
        } else {
            rect.width()
        };
        // Labels where they fit: every bar's number, or every fourth, …
        let bar_every = (28.0 / (spacing * 4.0)).ceil().max(1.0) as u32;
        let font = egui::FontId::monospace(9.0);
        for m in marks {
            let xx = x(m.t);
            let top = if m.downbeat {
                rect.top() + 12.0
            } else {
                rect.top() + 26.0
            };
            painter.line_segment(
                [egui::pos2(xx, top), egui::pos2(xx, rect.bottom())],
                egui::Stroke::new(1.0, egui::Color32::from_gray(if m.downbeat { 190 } else { 100 })),
            );
            if m.downbeat && m.bar % bar_every == 1 % bar_every {
                painter.text(
                    egui::pos2(xx + 2.0, rect.top() + 1.0),
                    egui::Align2::LEFT_TOP,
                    m.bar.to_string(),
                    font.clone(),
                    egui::Color32::from_gray(200),
                );
            }
            if spacing >= 9.0 {
                painter.text(
                    egui::pos2(xx + 1.5, rect.bottom() - 1.0),
                    egui::Align2::LEFT_BOTTOM,
                    m.count.to_string(),
                    font.clone(),
                    egui::Color32::from_gray(if m.count == 1 { 220 } else { 130 }),
                );
            }
        }
    }
    let px = x(position);
    painter.line_segment(
        [egui::pos2(px, rect.top()), egui::pos2(px, rect.bottom())],
        egui::Stroke::new(2.0, egui::Color32::from_rgb(240, 80, 70)),
    );
    let response = response.on_hover_text(
        "Click or drag to seek (shift-drag a beat to move it); blue: oscillator cycles; grey: beats, bars numbered, counts of eight below",
    );
    response.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Canvas, true, "beat strip"));
    let at = |p: egui::Pos2| ((p.x - rect.left()) / rect.width()).clamp(0.0, 1.0) as f64 * duration;
    // Beats move only where the grid is edited (the author's panel).
    if let Some(held) = held {
        if ui.input(|i| i.modifiers.shift) && response.drag_started() {
            let p = response.interact_pointer_pos()?;
            *held = crate::music::grid::nearest(&marks.iter().map(|m| m.t).collect::<Vec<f64>>(), at(p))
                .filter(|&i| (x(marks[i].t) - p.x).abs() <= 6.0);
        }
        if let Some(i) = *held {
            let p = response.interact_pointer_pos();
            if let Some(p) = p {
                painter.line_segment(
                    [egui::pos2(p.x, rect.top()), egui::pos2(p.x, rect.bottom())],
                    egui::Stroke::new(2.0, egui::Color32::from_rgb(250, 200, 80)),
                );
            }
            if response.drag_stopped() {
                *held = None;
                return p.map(|p| StripAction::MoveBeat(i, at(p)));
            }
            return None;
        }
    }
    if response.clicked() || response.dragged() {
        let p = response.interact_pointer_pos()?;
        return Some(StripAction::Seek(at(p)));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dance_tempo_gives_beats_from_its_offset() {
        let b = Beats::Dance {
            bpm: 120.0,
            offset_s: 0.25,
        };
        let t = b.times(2.0);
        assert_eq!(t, vec![0.25, 0.75, 1.25, 1.75]);
        // An offset past the first beat still starts the grid at the track's start.
        let b = Beats::Dance {
            bpm: 60.0,
            offset_s: 2.5,
        };
        assert_eq!(b.times(3.0), vec![0.5, 1.5, 2.5]);
    }

    /// A dance saved with a corrected grid opens on it, and a reset goes
    /// back to what it corrected (here the dance's tempo), not to nothing.
    #[test]
    fn a_saved_grid_shows_and_a_reset_goes_back_to_the_dance_tempo() {
        let grid = BeatGrid {
            beats: vec![0.1, 0.6, 1.1, 1.6],
            downbeats: vec![0.1],
        };
        let saved = choreo::Music {
            file: String::new(),
            bpm: Some(120.0),
            offset_s: 0.0,
            grid: Some(grid.clone()),
        };
        let options = PlaybackOptions {
            silent: true,
            ..PlaybackOptions::default()
        };
        let mut m = Music::open(Pcm::silence(4.0), "x".into(), Some(&saved), &options);
        assert_eq!(m.beats(), &Beats::Corrected(grid));
        let reset = choreo::Music { grid: None, ..saved };
        m.follow(Some(&reset));
        assert_eq!(
            m.beats(),
            &Beats::Dance {
                bpm: 120.0,
                offset_s: 0.0
            }
        );
    }

    /// The dance dialog's new tempo and offset reach the beats; its own
    /// tempo turned off, the music's beats are looked for.
    #[test]
    fn a_new_tempo_or_none_gives_new_beats() {
        let options = PlaybackOptions {
            silent: true,
            ..PlaybackOptions::default()
        };
        let at = |bpm, offset_s| choreo::Music {
            file: String::new(),
            bpm,
            offset_s,
            grid: None,
        };
        let mut m = Music::open(Pcm::silence(4.0), "x".into(), Some(&at(Some(120.0), 0.0)), &options);
        m.retempo(Some(&at(Some(96.0), 0.5)));
        assert_eq!(
            m.beats(),
            &Beats::Dance {
                bpm: 96.0,
                offset_s: 0.5
            }
        );
        m.retempo(Some(&at(None, 0.5)));
        // Silence has no beats to find.
        let mut found = m.beats().clone();
        for _ in 0..200 {
            if found != Beats::Finding {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
            found = m.beats().clone();
        }
        assert_eq!(found, Beats::Unknown);
    }

    #[test]
    fn a_dance_tempo_starts_a_bar_every_fourth_beat_from_its_offset() {
        let b = Beats::Dance {
            bpm: 120.0,
            offset_s: 0.25,
        };
        let m = b.marks(4.0);
        let down: Vec<f64> = m.iter().filter(|m| m.downbeat).map(|m| m.t).collect();
        assert_eq!(down, vec![0.25, 2.25]);
        assert_eq!(m.last().map(|m| (m.bar, m.count)), Some((2, 8)));
    }
}
